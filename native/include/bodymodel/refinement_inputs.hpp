// Input checks shared by the refinements (nonrigid_icp, surface_fit): what their native entry
// points need of a template shape, its faces and its landmarks. Each failure is InvalidInput
// with a sentence naming the row.
#pragma once
#include "bodymodel/types.hpp"

namespace bodymodel {

// Every row of P finite ("<name> row i has a non-finite coordinate; ...").
void check_finite_rows(const PointsRef& P, const char* name);

// S #k by 3 (k >= 3, finite), F #f by 3 (f >= 1, indices into S), landmarks: faces #L into F,
// barycentrics and targets #L by 3, finite. `method` names the caller in the messages.
void check_template_and_landmarks(const PointsRef& S, const FacesRef& F, const Eigen::VectorXi& landmark_faces,
                                  const PointsRef& landmark_bary, const PointsRef& landmark_targets,
                                  const char* method);

}  // namespace bodymodel
