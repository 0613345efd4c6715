// Compiled exact distances of a primitive collision scene (issue 24: speed 2), on coal, Pinocchio's fork
// of FCL that ships with the `pin` wheel (libcoal).
//
// cfsr_gym.collision.CollisionScene asks for the exact surface distance of every body-object and
// self pair whose broad-phase lower bound (SceneBounds in fastloop.cpp) lies below the scene's margin.
// Where the bodies and the objects are boxes, cylinders and spheres this module answers those queries in
// one call each (distances(), self_distances(); pair_points() for one pair) instead of one python-fcl call per pair. Meshes stay on the
// Python path: an object flagged as a mesh is left to the caller (its entries come back as the lower
// bound, `exact` false).
//
// Semantics are the scene's (cfsr_gym/collision/__init__.py): surface distance in m, 0 on contact or
// overlap (coal returns a negative signed distance there), nearest points in W, NaN where the distance is
// 0. coal's GJK runs to `gjk_tolerance`; tests/test_geometry.py checks every shape pair against an
// independent constrained minimisation within 1e-9 m.

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>
#include <vector>

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "coal/collision_data.h"
#include "coal/distance.h"
#include "coal/shape/geometric_shapes.h"

namespace py = pybind11;

using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Pairs = Eigen::Matrix<long, Eigen::Dynamic, 2, Eigen::RowMajor>;

namespace {

// Shape codes shared with cfsr_gym/collision/scene.py (_COMPILED_KINDS).
enum Kind : int { BOX = 0, CYLINDER = 1, SPHERE = 2, MESH = 3 };

std::shared_ptr<coal::CollisionGeometry> make_shape(int kind, const Eigen::Vector3d & size)
{
  switch (kind)
  {
  case BOX:
    return std::make_shared<coal::Box>(size[0], size[1], size[2]);
  case CYLINDER:
    return std::make_shared<coal::Cylinder>(size[0], size[1]);
  case SPHERE:
    return std::make_shared<coal::Sphere>(size[0]);
  case MESH:
    return nullptr;
  default:
    throw std::invalid_argument("shape kind must be 0 (box), 1 (cylinder), 2 (sphere) or 3 (mesh)");
  }
}

coal::Transform3s transform(const double * t)
{
  coal::Matrix3s r;
  r << t[0], t[1], t[2], t[4], t[5], t[6], t[8], t[9], t[10];
  return coal::Transform3s(r, coal::Vec3s(t[3], t[7], t[11]));
}

class PrimitiveDistances
{
  std::vector<std::shared_ptr<coal::CollisionGeometry>> bodies_, objects_;
  std::vector<coal::Transform3s> obj_tf_;
  std::vector<std::vector<std::unique_ptr<coal::ComputeDistance>>> body_obj_;
  std::vector<std::unique_ptr<coal::ComputeDistance>> self_;
  Pairs pairs_;
  double margin_;
  coal::DistanceRequest with_points_, without_points_;

  long nb() const { return static_cast<long>(bodies_.size()); }
  long no() const { return static_cast<long>(objects_.size()); }

  void check_placements(const Eigen::Ref<const RowMat> & T) const
  {
    if (T.rows() != nb() || T.cols() != 16)
      throw std::invalid_argument("placements must have shape (n_bodies, 16)");
  }

public:
  PrimitiveDistances(
    const std::vector<int> & body_kind, const RowMat & body_size, const std::vector<int> & obj_kind,
    const RowMat & obj_size, const RowMat & obj_T, const Pairs & pairs, double margin, double gjk_tolerance)
  : pairs_(pairs), margin_(margin), with_points_(true), without_points_(false)
  {
    const long nb_ = static_cast<long>(body_kind.size()), no_ = static_cast<long>(obj_kind.size());
    if (body_size.rows() != nb_ || body_size.cols() != 3 || obj_size.rows() != no_ || obj_size.cols() != 3 ||
        obj_T.rows() != no_ || obj_T.cols() != 16)
      throw std::invalid_argument("sizes must be (n, 3) and object placements (n_objects, 16)");
    for (long i = 0; i < nb_; ++i)
    {
      if (body_kind[i] == MESH)
        throw std::invalid_argument("robot bodies must be primitives (box, cylinder, sphere)");
      bodies_.push_back(make_shape(body_kind[i], body_size.row(i).transpose()));
    }
    for (long k = 0; k < no_; ++k)
    {
      objects_.push_back(make_shape(obj_kind[k], obj_size.row(k).transpose()));
      obj_tf_.push_back(transform(obj_T.row(k).data()));
    }
    for (long i = 0; i < nb_; ++i)
    {
      body_obj_.emplace_back();
      for (long k = 0; k < no_; ++k)
        body_obj_[i].push_back(
          objects_[k] ? std::make_unique<coal::ComputeDistance>(bodies_[i].get(), objects_[k].get()) : nullptr);
    }
    for (long n = 0; n < pairs_.rows(); ++n)
    {
      const long a = pairs_(n, 0), b = pairs_(n, 1);
      if (a < 0 || b < 0 || a >= nb_ || b >= nb_)
        throw std::invalid_argument("self pairs must index robot bodies");
      self_.push_back(std::make_unique<coal::ComputeDistance>(bodies_[a].get(), bodies_[b].get()));
    }
    for (auto * req : {&with_points_, &without_points_})
    {
      req->gjk_tolerance = gjk_tolerance;
      req->abs_err = 0.0;
      req->rel_err = 0.0;
    }
  }

  // Body-object distances: T (nb, 16) placements, lower (nb, no) broad-phase lower bounds. Every pair with
  // lower < margin on a primitive object is computed exactly; returns (distance, nearest points on the
  // bodies, on the objects, exact mask). The queries run without the GIL (the native vector env's threads
  // overlap them); the Python arrays are made after it is taken back.
  py::tuple distances(const Eigen::Ref<const RowMat> & T, const Eigen::Ref<const RowMat> & lower) const
  {
    check_placements(T);
    if (lower.rows() != nb() || lower.cols() != no())
      throw std::invalid_argument("lower bounds must have shape (n_bodies, n_objects)");
    const double nan = std::numeric_limits<double>::quiet_NaN();
    const long n = nb() * no();
    RowMat dist = lower;
    std::vector<double> pb(3 * n, nan), po(3 * n, nan);
    std::vector<char> ex(n, 0);
    {
      py::gil_scoped_release release;
      for (long i = 0; i < nb(); ++i)
      {
        const coal::Transform3s tf = transform(T.row(i).data());
        for (long k = 0; k < no(); ++k)
        {
          const long ik = i * no() + k;
          ex[ik] = lower(i, k) < margin_;
          if (!ex[ik] || !body_obj_[i][k])
            continue;
          coal::DistanceResult res;
          const double d = (*body_obj_[i][k])(tf, obj_tf_[k], with_points_, res);
          if (d > 0)
          {
            dist(i, k) = d;
            for (int j = 0; j < 3; ++j)
            {
              pb[3 * ik + j] = res.nearest_points[0][j];
              po[3 * ik + j] = res.nearest_points[1][j];
            }
          }
          else
            dist(i, k) = 0.0;
        }
      }
    }
    py::array_t<double> p_body({nb(), no(), 3L}), p_obj({nb(), no(), 3L});
    py::array_t<bool> exact({nb(), no()});
    std::copy(pb.begin(), pb.end(), p_body.mutable_data());
    std::copy(po.begin(), po.end(), p_obj.mutable_data());
    bool * e = exact.mutable_data();
    for (long ik = 0; ik < n; ++ik)
      e[ik] = ex[ik] != 0;
    return py::make_tuple(dist, p_body, p_obj, exact);
  }

  // Each body's smallest distance to its self-collision partners: exact where the pair's lower bound
  // (self_lower, one per pair) is below margin, that bound elsewhere; inf for a body without partners.
  Eigen::VectorXd self_distances(const Eigen::Ref<const RowMat> & T, const Eigen::Ref<const Eigen::VectorXd> & self_lower) const
  {
    check_placements(T);
    if (self_lower.size() != pairs_.rows())
      throw std::invalid_argument("self lower bounds must have one entry per self pair");
    Eigen::VectorXd best = Eigen::VectorXd::Constant(nb(), std::numeric_limits<double>::infinity());
    py::gil_scoped_release release;  // plain C++ from here on (the result converts after the return)
    std::vector<coal::Transform3s> tf(nb());
    std::vector<bool> have(nb(), false);
    for (long n = 0; n < pairs_.rows(); ++n)
    {
      const long a = pairs_(n, 0), c = pairs_(n, 1);
      double x = self_lower[n];
      if (x < margin_)
      {
        for (long i : {a, c})
          if (!have[i])
          {
            tf[i] = transform(T.row(i).data());
            have[i] = true;
          }
        coal::DistanceResult res;
        x = std::max((*self_[n])(tf[a], tf[c], without_points_, res), 0.0);
      }
      best[a] = std::min(best[a], x);
      best[c] = std::min(best[c], x);
    }
    return best;
  }

  // The exact distance of body i at placement t (16) to object k with the two nearest points in W:
  // (d, p_body, p_object), or (0, None, None) on contact: the single pairs of the controller-rate keep-out
  // check, the planner's batches and its target witness.
  py::tuple pair_points(long i, long k, const Eigen::Ref<const Eigen::VectorXd> & t) const
  {
    if (i < 0 || i >= nb() || k < 0 || k >= no() || t.size() != 16)
      throw std::invalid_argument("pair_points(i, k, t): body and object indices in range, t of 16 entries");
    if (!body_obj_[i][k])
      throw std::invalid_argument("pair_points(i, k, t): object k is a mesh (Python path)");
    coal::DistanceResult res;
    const double d = (*body_obj_[i][k])(transform(t.data()), obj_tf_[k], with_points_, res);
    if (!(d > 0))
      return py::make_tuple(0.0, py::none(), py::none());
    return py::make_tuple(
      d, Eigen::Vector3d(res.nearest_points[0]), Eigen::Vector3d(res.nearest_points[1]));
  }
};

} // namespace

PYBIND11_MODULE(_geometry, m)
{
  m.doc() = "Compiled exact distances of a primitive collision scene, on coal (see geometry.cpp)";
  m.attr("COAL_VERSION") = COAL_VERSION;
  py::class_<PrimitiveDistances>(m, "PrimitiveDistances")
    .def(
      py::init<
        const std::vector<int> &, const RowMat &, const std::vector<int> &, const RowMat &, const RowMat &,
        const Pairs &, double, double>(),
      py::arg("body_kind"), py::arg("body_size"), py::arg("obj_kind"), py::arg("obj_size"), py::arg("obj_T"),
      py::arg("pairs"), py::arg("margin"), py::arg("gjk_tolerance"))
    .def("distances", &PrimitiveDistances::distances)
    .def("self_distances", &PrimitiveDistances::self_distances)
    .def("pair_points", &PrimitiveDistances::pair_points);
}
