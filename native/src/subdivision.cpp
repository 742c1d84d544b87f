// Catmull-Clark refinement as sparse operators (OpenSubdiv Far) and the cage least-squares fit.
#include "bodymodel/subdivision.hpp"

#include <Eigen/Geometry>
#include <opensubdiv/far/error.h>
#include <opensubdiv/far/primvarRefiner.h>
#include <opensubdiv/far/stencilTable.h>
#include <opensubdiv/far/stencilTableFactory.h>
#include <opensubdiv/far/topologyDescriptor.h>
#include <opensubdiv/far/topologyRefinerFactory.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <mutex>
#include <string>

#include "bodymodel/errors.hpp"

namespace bodymodel {
namespace {

namespace Far = OpenSubdiv::Far;
namespace Sdc = OpenSubdiv::Sdc;

// OpenSubdiv reports topology problems through a global callback (it would print them). Record
// the messages instead (never throw from the callback) and turn them into one sentence after.
std::mutex g_osd_mutex;
std::string g_osd_messages;

void record_osd_error(Far::ErrorType, const char* message) {
  if (g_osd_messages.size() < 2000) {
    if (!g_osd_messages.empty()) g_osd_messages += "; ";
    g_osd_messages += message ? message : "(no message)";
  }
}
void record_osd_warning(const char* message) { record_osd_error(Far::FAR_RUNTIME_ERROR, message); }

void check_cage(const Cage& cage) {
  if (cage.n_vertices < 3) {
    throw InvalidInput("the cage needs at least 3 vertices; it has " + std::to_string(cage.n_vertices) + ".");
  }
  if (cage.face_counts.empty()) throw InvalidInput("the cage has no faces; give at least one polygon.");
  long total = 0;
  for (size_t f = 0; f < cage.face_counts.size(); ++f) {
    if (cage.face_counts[f] < 3) {
      throw InvalidInput("cage face " + std::to_string(f) + " has " + std::to_string(cage.face_counts[f]) +
                         " corners; every face needs at least 3.");
    }
    total += cage.face_counts[f];
  }
  if (total != static_cast<long>(cage.face_vertices.size())) {
    throw InvalidInput("the face corner counts add up to " + std::to_string(total) + " but " +
                       std::to_string(cage.face_vertices.size()) +
                       " face vertex indices were given; they must match.");
  }
  long k = 0;
  for (size_t f = 0; f < cage.face_counts.size(); ++f) {
    for (int j = 0; j < cage.face_counts[f]; ++j, ++k) {
      const int v = cage.face_vertices[k];
      if (v < 0 || v >= cage.n_vertices) {
        throw InvalidInput("cage face " + std::to_string(f) + " refers to vertex " + std::to_string(v) +
                           ", but the cage has " + std::to_string(cage.n_vertices) +
                           " vertices (valid indices are 0.." + std::to_string(cage.n_vertices - 1) + ").");
      }
      for (int i = 0; i < j; ++i) {
        if (cage.face_vertices[k - j + i] == v) {
          throw InvalidInput("cage face " + std::to_string(f) + " uses vertex " + std::to_string(v) +
                             " twice; remove the repeated corner.");
        }
      }
    }
  }
}

std::unique_ptr<Far::TopologyRefiner> make_refiner(const Cage& cage, int level, BoundaryRule boundary) {
  Sdc::Options sdc;
  sdc.SetVtxBoundaryInterpolation(boundary == BoundaryRule::EdgeOnly ? Sdc::Options::VTX_BOUNDARY_EDGE_ONLY
                                                                     : Sdc::Options::VTX_BOUNDARY_EDGE_AND_CORNER);
  sdc.SetFVarLinearInterpolation(Sdc::Options::FVAR_LINEAR_BOUNDARIES);
  sdc.SetCreasingMethod(Sdc::Options::CREASE_UNIFORM);
  sdc.SetTriangleSubdivision(Sdc::Options::TRI_SUB_CATMARK);

  Far::TopologyDescriptor desc;
  desc.numVertices = cage.n_vertices;
  desc.numFaces = static_cast<int>(cage.face_counts.size());
  desc.numVertsPerFace = cage.face_counts.data();
  desc.vertIndicesPerFace = cage.face_vertices.data();

  using Factory = Far::TopologyRefinerFactory<Far::TopologyDescriptor>;
  Factory::Options fopt(Sdc::SCHEME_CATMARK, sdc);
  fopt.validateFullTopology = true;

  std::unique_ptr<Far::TopologyRefiner> refiner;
  std::string messages;
  {
    std::lock_guard<std::mutex> lock(g_osd_mutex);
    g_osd_messages.clear();
    Far::SetErrorCallback(record_osd_error);
    Far::SetWarningCallback(record_osd_warning);
    refiner.reset(Factory::Create(desc, fopt));
    if (refiner) {
      Far::TopologyRefiner::UniformOptions uopt(level);
      uopt.fullTopologyInLastLevel = true;    // the limit masks need the last level's full topology
      uopt.orderVerticesFromFacesFirst = false;  // vertex children first: refined i < #C is cage i
      refiner->RefineUniform(uopt);
    }
    messages = g_osd_messages;
    Far::SetErrorCallback(nullptr);
    Far::SetWarningCallback(nullptr);
  }
  if (!refiner) {
    throw InvalidInput("OpenSubdiv could not build the cage topology" +
                       (messages.empty() ? std::string(".") : ": " + messages + ".") +
                       " Check that every edge is shared by at most two faces with a consistent winding.");
  }
  return refiner;
}

// PrimvarRefiner "primvar" that records weights as sparse triplets: dst[row].AddWithWeight(src[col], w)
// adds (row, col, w). The source is the identity of the last level (src[col] is just an index).
struct UnitSource {
  struct Unit {
    int index;
  };
  Unit operator[](int i) const { return Unit{i}; }
};

struct TripletSink {
  struct Row {
    std::vector<Eigen::Triplet<double>>* out;
    int row;
    void Clear() {}  // PrimvarRefiner clears each destination once, before adding to it
    void AddWithWeight(const UnitSource::Unit& u, double w) {
      if (w != 0.0) out->emplace_back(row, u.index, w);
    }
  };
  std::vector<Eigen::Triplet<double>>* out;
  Row operator[](int i) const { return Row{out, i}; }
};

SparseMatrix stencils_to_sparse(const Far::StencilTableReal<double>& table, int n_rows, int n_cols) {
  std::vector<Eigen::Triplet<double>> trip;
  trip.reserve(table.GetControlIndices().size());
  const auto& sizes = table.GetSizes();
  const auto& offsets = table.GetOffsets();
  const auto& idx = table.GetControlIndices();
  const auto& w = table.GetWeights();
  for (int s = 0; s < n_rows; ++s) {
    const int o = offsets[s];
    for (int j = 0; j < sizes[s]; ++j) {
      if (w[o + j] != 0.0) trip.emplace_back(s, idx[o + j], w[o + j]);
    }
  }
  SparseMatrix M(n_rows, n_cols);
  M.setFromTriplets(trip.begin(), trip.end());
  M.makeCompressed();
  return M;
}

// (M * S) for M given as triplets (limit masks on the last level's vertices), row by row with a
// dense scatter accumulator: each output row combines the few S rows its mask names. Much faster
// than a general sparse-sparse product here (small masks, S rows of ~16-50 entries).
SparseMatrix compose_rows(std::vector<Eigen::Triplet<double>>& t, const SparseMatrix& S) {
  std::stable_sort(t.begin(), t.end(), [](const Eigen::Triplet<double>& a, const Eigen::Triplet<double>& b) {
    return a.row() < b.row();
  });
  const Eigen::Index n_rows = S.rows(), n_cols = S.cols();
  std::vector<double> acc(static_cast<size_t>(n_cols), 0.0);
  std::vector<char> seen(static_cast<size_t>(n_cols), 0);
  std::vector<int> touched;
  std::vector<Eigen::Triplet<double>> out;
  out.reserve(t.size() * 4);
  size_t k = 0;
  for (Eigen::Index r = 0; r < n_rows; ++r) {
    touched.clear();
    for (; k < t.size() && t[k].row() == r; ++k) {
      const double w = t[k].value();
      for (SparseMatrix::InnerIterator it(S, t[k].col()); it; ++it) {
        const int c = static_cast<int>(it.col());
        if (!seen[c]) {
          seen[c] = 1;
          touched.push_back(c);
        }
        acc[c] += w * it.value();
      }
    }
    for (int c : touched) {
      if (acc[c] != 0.0) out.emplace_back(static_cast<int>(r), c, acc[c]);
      acc[c] = 0.0;
      seen[c] = 0;
    }
  }
  SparseMatrix M(n_rows, n_cols);
  M.setFromTriplets(out.begin(), out.end());
  M.makeCompressed();
  return M;
}

void check_rows(const PointsRef& cage, int n, const char* what) {
  if (cage.rows() != n) {
    throw InvalidInput(std::string(what) + " has " + std::to_string(cage.rows()) + " rows but the cage has " +
                       std::to_string(n) + " vertices; give one row per cage vertex.");
  }
}

}  // namespace

SubdivisionSurface SubdivisionSurface::build(const Cage& cage, const SubdivisionOptions& options) {
  if (options.level < 1 || options.level > 3) {
    throw InvalidInput("the subdivision level must be 1, 2 or 3; got " + std::to_string(options.level) + ".");
  }
  check_cage(cage);
  auto refiner = make_refiner(cage, options.level, options.boundary);

  SubdivisionSurface sd;
  sd.level_ = options.level;
  sd.n_cage_ = cage.n_vertices;
  sd.boundary_ = options.boundary;

  const Far::TopologyLevel& last = refiner->GetLevel(options.level);
  const int n_refined = last.GetNumVertices();

  // S: stencils of the last level straight from the control vertices (intermediate levels are
  // factorised away, not emitted): one sparse row per refined vertex.
  {
    Far::StencilTableFactoryReal<double>::Options sopt;
    sopt.generateIntermediateLevels = false;
    sopt.factorizeIntermediateLevels = true;
    sopt.generateOffsets = true;
    sopt.generateControlVerts = false;
    sopt.maxLevel = static_cast<unsigned>(options.level);
    std::unique_ptr<const Far::StencilTableReal<double>> table(
        Far::StencilTableFactoryReal<double>::Create(*refiner, sopt));
    if (!table || table->GetNumStencils() != n_refined) {
      throw NumericalError("OpenSubdiv returned an unexpected stencil table for the refinement (" +
                           std::to_string(table ? table->GetNumStencils() : -1) + " stencils for " +
                           std::to_string(n_refined) + " refined vertices).");
    }
    sd.S_ = stencils_to_sparse(*table, n_refined, cage.n_vertices);
  }

  // Refined quads, in the cage's winding.
  sd.quads_.resize(last.GetNumFaces(), 4);
  for (int f = 0; f < last.GetNumFaces(); ++f) {
    Far::ConstIndexArray fv = last.GetFaceVertices(f);
    if (fv.size() != 4) throw NumericalError("a refined Catmull-Clark face is not a quad.");
    for (int j = 0; j < 4; ++j) sd.quads_(f, j) = fv[j];
  }

  if (options.limit) {
    // Limit masks of the last level (position, two tangents) on the identity of that level,
    // then composed with S: Lp = Mp * S, Du = Mu * S, Dv = Mv * S.
    std::vector<Eigen::Triplet<double>> tp, tu, tv;
    tp.reserve(size_t(n_refined) * 9);
    tu.reserve(size_t(n_refined) * 9);
    tv.reserve(size_t(n_refined) * 9);
    TripletSink sp{&tp}, su{&tu}, sv{&tv};
    Far::PrimvarRefinerReal<double> primvar(*refiner);
    primvar.Limit(UnitSource{}, sp, su, sv);
    auto to_sparse = [&](std::vector<Eigen::Triplet<double>>& t) { return compose_rows(t, sd.S_); };
    sd.Lp_ = to_sparse(tp);
    sd.Du_ = to_sparse(tu);
    sd.Dv_ = to_sparse(tv);

  }
  return sd;
}

Faces SubdivisionSurface::refined_triangles() const {
  Faces T(quads_.rows() * 2, 3);
  for (Eigen::Index f = 0; f < quads_.rows(); ++f) {
    T.row(2 * f) << quads_(f, 0), quads_(f, 1), quads_(f, 2);
    T.row(2 * f + 1) << quads_(f, 0), quads_(f, 2), quads_(f, 3);
  }
  return T;
}

Points SubdivisionSurface::refine(const PointsRef& cage) const {
  check_rows(cage, n_cage_, "the cage vertex array");
  return S_ * cage;
}

Points SubdivisionSurface::limit_positions(const PointsRef& cage) const {
  check_rows(cage, n_cage_, "the cage vertex array");
  if (!has_limit()) throw InvalidInput("this subdivision surface was built without limit operators (limit = false).");
  return Lp_ * cage;
}

Points SubdivisionSurface::limit_normals(const PointsRef& cage) const {
  check_rows(cage, n_cage_, "the cage vertex array");
  if (!has_limit()) throw InvalidInput("this subdivision surface was built without limit operators (limit = false).");
  const Points du = Du_ * cage;
  const Points dv = Dv_ * cage;
  // The tangent masks' local frame follows each vertex's edge order, so Du x Dv is oriented by the
  // topology, not by the caller's winding: orient it like the refined quads around the vertex
  // (sum of the quads' diagonal cross products on the limit points).
  const Points p = Lp_ * cage;
  Points around = Points::Zero(p.rows(), 3);
  for (Eigen::Index f = 0; f < quads_.rows(); ++f) {
    const Eigen::RowVector3d d1 = p.row(quads_(f, 2)) - p.row(quads_(f, 0));
    const Eigen::RowVector3d d2 = p.row(quads_(f, 3)) - p.row(quads_(f, 1));
    const Eigen::RowVector3d fn = d1.cross(d2);
    for (int j = 0; j < 4; ++j) around.row(quads_(f, j)) += fn;
  }
  Points n(du.rows(), 3);
  for (Eigen::Index i = 0; i < du.rows(); ++i) {
    Eigen::RowVector3d c = du.row(i).cross(dv.row(i));
    if (c.dot(around.row(i)) < 0.0) c = -c;
    const double len = c.norm();
    n.row(i) = (len > 0.0 && std::isfinite(len)) ? Eigen::RowVector3d(c / len) : Eigen::RowVector3d::Zero();
  }
  return n;
}

SparseMatrix subdivision_matrix(const Cage& cage, int level, BoundaryRule boundary) {
  SubdivisionOptions opt;
  opt.level = level;
  opt.boundary = boundary;
  opt.limit = false;
  return SubdivisionSurface::build(cage, opt).refine_operator();
}

SparseMatrix cage_laplacian(const Cage& cage) {
  check_cage(cage);
  std::vector<std::pair<int, int>> edges;
  edges.reserve(cage.face_vertices.size());
  long k = 0;
  for (int count : cage.face_counts) {
    for (int j = 0; j < count; ++j) {
      int a = cage.face_vertices[k + j], b = cage.face_vertices[k + (j + 1) % count];
      edges.emplace_back(std::min(a, b), std::max(a, b));
    }
    k += count;
  }
  std::sort(edges.begin(), edges.end());
  edges.erase(std::unique(edges.begin(), edges.end()), edges.end());
  std::vector<int> degree(cage.n_vertices, 0);
  for (auto& e : edges) {
    ++degree[e.first];
    ++degree[e.second];
  }
  std::vector<Eigen::Triplet<double>> trip;
  trip.reserve(edges.size() * 2 + cage.n_vertices);
  for (int i = 0; i < cage.n_vertices; ++i) {
    if (degree[i] > 0) trip.emplace_back(i, i, 1.0);
  }
  for (auto& e : edges) {
    trip.emplace_back(e.first, e.second, -1.0 / degree[e.first]);
    trip.emplace_back(e.second, e.first, -1.0 / degree[e.second]);
  }
  SparseMatrix L(cage.n_vertices, cage.n_vertices);
  L.setFromTriplets(trip.begin(), trip.end());
  L.makeCompressed();
  return L;
}

CageFit::CageFit(const SparseMatrix& S, const SparseMatrix& laplacian, double mu) : mu_(mu) {
  if (!(mu >= 0.0) || !std::isfinite(mu)) {
    throw InvalidInput("the smoothness weight mu must be a finite number >= 0; got " + std::to_string(mu) + ".");
  }
  if (S.rows() < S.cols() || S.cols() == 0) {
    throw InvalidInput("the subdivision operator must have at least as many rows (refined vertices, " +
                       std::to_string(S.rows()) + ") as columns (cage vertices, " + std::to_string(S.cols()) +
                       ") and at least one column.");
  }
  if (mu > 0.0 && (laplacian.rows() != S.cols() || laplacian.cols() != S.cols())) {
    throw InvalidInput("the Laplacian must be #C by #C with #C = " + std::to_string(S.cols()) +
                       " cage vertices; got " + std::to_string(laplacian.rows()) + " by " +
                       std::to_string(laplacian.cols()) + ".");
  }
  St_ = Eigen::SparseMatrix<double>(S.transpose());
  Eigen::SparseMatrix<double> A = St_ * Eigen::SparseMatrix<double>(S);
  if (mu > 0.0) {
    Eigen::SparseMatrix<double> Lc(laplacian);
    LtL_ = Eigen::SparseMatrix<double>(Lc.transpose()) * Lc;
    A += mu * LtL_;
  }
  ldlt_.compute(A);
  if (ldlt_.info() != Eigen::Success) {
    throw NumericalError("the cage fit's normal equations could not be factorised (S^T S + mu Lap^T Lap is "
                         "singular); use mu > 0 or check that every cage vertex influences the surface.");
  }
  // A rank-deficient A can still "succeed" in LDLT with a tiny pivot: check the pivots.
  const Eigen::VectorXd d = ldlt_.vectorD();
  const double dmax = d.cwiseAbs().maxCoeff();
  if (!(d.minCoeff() > 1e-13 * dmax)) {
    char buf[96];
    std::snprintf(buf, sizeof buf, "a pivot of %.3g against %.3g", d.minCoeff(), dmax);
    throw NumericalError(std::string("the cage fit's normal equations are singular (") + buf +
                         "); use mu > 0, or check that every cage vertex influences the surface.");
  }
}

Points CageFit::solve(const PointsRef& targets) const {
  if (targets.rows() != St_.cols()) {
    throw InvalidInput("the fit targets have " + std::to_string(targets.rows()) + " rows but the operator has " +
                       std::to_string(St_.cols()) + " refined vertices; give one target per refined vertex.");
  }
  Eigen::MatrixXd rhs = St_ * targets;
  Eigen::MatrixXd c = ldlt_.solve(rhs);
  return Points(c);
}

Points CageFit::solve(const PointsRef& targets, const PointsRef& prior) const {
  if (targets.rows() != St_.cols()) {
    throw InvalidInput("the fit targets have " + std::to_string(targets.rows()) + " rows but the operator has " +
                       std::to_string(St_.cols()) + " refined vertices; give one target per refined vertex.");
  }
  if (prior.rows() != St_.rows()) {
    throw InvalidInput("the prior cage has " + std::to_string(prior.rows()) + " rows but the cage has " +
                       std::to_string(St_.rows()) + " vertices.");
  }
  Eigen::MatrixXd rhs = St_ * targets;
  if (mu_ > 0.0) rhs += mu_ * (LtL_ * prior);
  Eigen::MatrixXd c = ldlt_.solve(rhs);
  return Points(c);
}

}  // namespace bodymodel
