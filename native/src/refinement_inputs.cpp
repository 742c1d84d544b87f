// Input checks shared by the refinements; see refinement_inputs.hpp.
#include "bodymodel/refinement_inputs.hpp"

#include <sstream>

#include "bodymodel/errors.hpp"

namespace bodymodel {

void check_finite_rows(const PointsRef& P, const char* name) {
  for (Eigen::Index i = 0; i < P.rows(); ++i)
    if (!P.row(i).allFinite()) {
      std::ostringstream os;
      os << name << " row " << i << " has a non-finite coordinate; fix or remove it.";
      throw InvalidInput(os.str());
    }
}

void check_template_and_landmarks(const PointsRef& S, const FacesRef& F, const Eigen::VectorXi& lm_face,
                                  const PointsRef& lm_bary, const PointsRef& lm_target, const char* method) {
  const Eigen::Index k = S.rows();
  if (k < 3) {
    std::ostringstream os;
    os << "The template needs at least 3 vertices for " << method << ".";
    throw InvalidInput(os.str());
  }
  if (F.rows() == 0) {
    std::ostringstream os;
    os << "The template has no faces; " << method << " needs its triangles.";
    throw InvalidInput(os.str());
  }
  check_finite_rows(S, "start shape");
  for (Eigen::Index f = 0; f < F.rows(); ++f)
    for (int c = 0; c < 3; ++c)
      if (F(f, c) < 0 || F(f, c) >= k) {
        std::ostringstream os;
        os << "Template face " << f << " refers to vertex " << F(f, c) << " but the start shape has " << k
           << " vertices; they must come from the same template.";
        throw InvalidInput(os.str());
      }
  const Eigen::Index L = lm_face.size();
  if (lm_bary.rows() != L || lm_target.rows() != L)
    throw InvalidInput("landmark_faces, landmark_bary and landmark_targets must have the same number of rows.");
  check_finite_rows(lm_target, "landmark target");
  check_finite_rows(lm_bary, "landmark barycentric");
  for (Eigen::Index l = 0; l < L; ++l)
    if (lm_face[l] < 0 || lm_face[l] >= F.rows()) {
      std::ostringstream os;
      os << "Landmark " << l << " lies on face " << lm_face[l] << ", outside the template's " << F.rows() << " faces.";
      throw InvalidInput(os.str());
    }
}

}  // namespace bodymodel
