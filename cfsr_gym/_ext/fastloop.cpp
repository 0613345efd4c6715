// Compiled inner loop of cfsr_gym.simulation.ClosedLoop.step (issue 10: env speed).
//
// One call runs the n inner steps of one agent step: reference sample, DCT coupling reference,
// adaptive H-infinity controller (cfsr_gym/controller.py HInfController.compute, saturation,
// anti-windup, adaptation, empty-tank branch), fuel burn (cfsr_gym/fuel.py), plant base inertia
// following the fuel (RobotModel.set_fuel), disturbance mapping and RK4 with Pinocchio's ABA.
// It is a transcription of the Python reference path, operation by operation; the Python path stays
// the reference and tests/test_fastpath.py proves the two equal.
//
// The Pinocchio models are rebuilt here from the Python models (joint types, placements, inertias), and
// every call goes to the explicit template instantiations of libpinocchio_default.so (the library the
// Python bindings use), through Eigen::Ref<const VectorXd> arguments.

#include <chrono>
#include <cmath>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "pinocchio/algorithm/aba.hpp"
#include "pinocchio/algorithm/crba.hpp"
#include "pinocchio/algorithm/frames.hpp"
#include "pinocchio/algorithm/rnea.hpp"
#include "pinocchio/multibody.hpp"

namespace py = pybind11;
namespace pin = pinocchio;

using Eigen::Matrix3d;
using Eigen::MatrixXd;
using Eigen::Vector3d;
using Eigen::VectorXd;
using RefV = Eigen::Ref<const VectorXd>;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Model = pin::Model;
using Data = pin::Data;

namespace {

// The paper robot's size (six arm joints): its step is instantiated with fixed-size blocks (the numbers
// the Python reference was checked against); any other arm of n >= 1 revolute joints runs the same code
// with dynamic sizes.
constexpr int PAPER_NQ = 12;

// Blocks of a compile-time size N (the paper robot's fixed-size instance) or, with N = Eigen::Dynamic, of
// the run-time size n (this Eigen asserts on tail<Dynamic>(n) and friends, so the two are spelled apart).
template <int N, typename V>
inline auto tail_n(V & v, Eigen::Index n)
{
  if constexpr (N == Eigen::Dynamic)
    return v.tail(n);
  else
    return v.template tail<N>();
}

template <int N, typename V>
inline auto head_n(V & v, Eigen::Index n)
{
  if constexpr (N == Eigen::Dynamic)
    return v.head(n);
  else
    return v.template head<N>();
}

template <int N, typename V>
inline auto segment_n(V & v, Eigen::Index start, Eigen::Index n)
{
  if constexpr (N == Eigen::Dynamic)
    return v.segment(start, n);
  else
    return v.template segment<N>(start);
}

// The 6 x n top-right block (base rows, arm columns) and the n right columns of a 6-row matrix.
template <int N, typename M>
inline auto top_right_n(M & m, Eigen::Index n)
{
  if constexpr (N == Eigen::Dynamic)
    return m.topRightCorner(6, n);
  else
    return m.template topRightCorner<6, N>();
}

template <int N, typename M>
inline auto right_cols_n(M & m, Eigen::Index n)
{
  if constexpr (N == Eigen::Dynamic)
    return m.rightCols(n);
  else
    return m.template rightCols<N>();
}

const VectorXd & call_aba(const Model & m, Data & d, const RefV & q, const RefV & v, const RefV & tau)
{
  return pin::aba<double, 0, pin::JointCollectionDefaultTpl, RefV, RefV, RefV>(
    m, d, q, v, tau, pin::Convention::LOCAL);
}

const VectorXd & call_nle(const Model & m, Data & d, const RefV & q, const RefV & v)
{
  return pin::nonLinearEffects<double, 0, pin::JointCollectionDefaultTpl, RefV, RefV>(m, d, q, v);
}

const VectorXd & call_rnea(const Model & m, Data & d, const RefV & q, const RefV & v, const RefV & a)
{
  return pin::rnea<double, 0, pin::JointCollectionDefaultTpl, RefV, RefV, RefV>(m, d, q, v, a);
}

// (The wrappers have their own names: with a VectorXd argument, argument-dependent lookup would prefer
// Pinocchio's templates to the Eigen::Ref overloads and instantiate them here.)
// pin.crba as the Python binding returns it: both triangles filled.
MatrixXd call_crba(const Model & m, Data & d, const RefV & q)
{
  pin::crba<double, 0, pin::JointCollectionDefaultTpl, RefV>(m, d, q, pin::Convention::LOCAL);
  MatrixXd out = d.M;
  out.triangularView<Eigen::StrictlyLower>() = out.transpose().triangularView<Eigen::StrictlyLower>();
  return out;
}

// call_crba into a caller's matrix (fixed-size for the paper robot: no allocation).
template <class M>
void crba_into(const Model & m, Data & d, const RefV & q, M & out)
{
  pin::crba<double, 0, pin::JointCollectionDefaultTpl, RefV>(m, d, q, pin::Convention::LOCAL);
  out = d.M;
  out.template triangularView<Eigen::StrictlyLower>() = out.transpose().template triangularView<Eigen::StrictlyLower>();
}

// Lower Cholesky of an SPD 6x6 (false, like LAPACK's info != 0, on a non-positive or NaN pivot).
bool cholesky(const Eigen::Matrix<double, 6, 6> & a, Eigen::Matrix<double, 6, 6> & l)
{
  l.setZero();
  for (int j = 0; j < 6; ++j)
  {
    double s = a(j, j);
    for (int k = 0; k < j; ++k)
      s -= l(j, k) * l(j, k);
    if (!(s > 0.0))
      return false;
    const double ljj = std::sqrt(s);
    l(j, j) = ljj;
    for (int i = j + 1; i < 6; ++i)
    {
      double t = a(i, j);
      for (int k = 0; k < j; ++k)
        t -= l(i, k) * l(j, k);
      l(i, j) = t / ljj;
    }
  }
  return true;
}

Eigen::Matrix<double, 6, 1>
chol_solve(const Eigen::Matrix<double, 6, 6> & l, const Eigen::Matrix<double, 6, 1> & b)
{
  Eigen::Matrix<double, 6, 1> y;
  for (int i = 0; i < 6; ++i)
  {
    double t = b(i);
    for (int k = 0; k < i; ++k)
      t -= l(i, k) * y(k);
    y(i) = t / l(i, i);
  }
  Eigen::Matrix<double, 6, 1> x;
  for (int i = 5; i >= 0; --i)
  {
    double t = y(i);
    for (int k = i + 1; k < 6; ++k)
      t -= l(k, i) * x(k);
    x(i) = t / l(i, i);
  }
  return x;
}

// E(phi) of conventions.euler_zyx_rate_matrix (phi = [z, y, x]) and its derivative along rates w.
Matrix3d euler_e(double sz, double cz, double sy, double cy)
{
  Matrix3d e;
  e << 0.0, -sz, cz * cy, 0.0, cz, sz * cy, 1.0, 0.0, -sy;
  return e;
}

struct Trig
{
  double sz, cz, sy, cy, wz, wy, vx;
};

// Joint description from Python: kind 0 = root (Translation + SphericalZYX composite), 1/2/3 = RX/RY/RZ,
// 4 = RevoluteUnaligned(axis).
Model build_model(
  const std::vector<int> & kinds,
  const std::vector<int> & parents,
  const std::vector<Eigen::Matrix4d> & placements,
  const std::vector<Vector3d> & axes)
{
  Model model;
  for (std::size_t i = 0; i < kinds.size(); ++i)
  {
    const Eigen::Matrix4d & h = placements[i];
    pin::SE3 m(Matrix3d(h.block<3, 3>(0, 0)), Vector3d(h.block<3, 1>(0, 3)));
    const std::string name = "j" + std::to_string(i + 1);
    const pin::JointIndex parent = static_cast<pin::JointIndex>(parents[i]);
    switch (kinds[i])
    {
    case 0: {
      pin::JointModelComposite root(2);
      root.addJoint(pin::JointModelTranslation());
      root.addJoint(pin::JointModelSphericalZYX());
      model.addJoint(parent, root, m, name);
      break;
    }
    case 1:
      model.addJoint(parent, pin::JointModelRX(), m, name);
      break;
    case 2:
      model.addJoint(parent, pin::JointModelRY(), m, name);
      break;
    case 3:
      model.addJoint(parent, pin::JointModelRZ(), m, name);
      break;
    case 4:
      model.addJoint(parent, pin::JointModelRevoluteUnaligned(axes[i]), m, name);
      break;
    default:
      throw std::invalid_argument("unsupported joint kind");
    }
  }
  model.gravity.setZero();
  return model;
}

class FastLoop
{
  pin::FrameIndex ee_frame_ = 0;
  std::vector<pin::JointIndex> geom_joint_;
  std::vector<pin::SE3> geom_place_;

public:
  Model plant, nom;
  Data pd, nd;

  FastLoop(
    const std::vector<int> & kinds,
    const std::vector<int> & parents,
    const std::vector<Eigen::Matrix4d> & placements,
    const std::vector<Vector3d> & axes)
  : plant(build_model(kinds, parents, placements, axes))
  , nom(plant)
  , pd(plant)
  , nd(nom)
  {
    if (plant.nq != plant.nv || plant.nq < 7)
      throw std::invalid_argument("the fast path needs nq = nv = 6 + n, n >= 1 arm joints");
  }

  // Copy every body inertia (mass, lever, 3x3 rotational inertia about the CoM) of one model.
  void set_inertias(bool which_plant, const std::vector<double> & mass,
                    const std::vector<Vector3d> & lever, const std::vector<Matrix3d> & inertia)
  {
    Model & m = which_plant ? plant : nom;
    if (mass.size() != m.inertias.size())
      throw std::invalid_argument("wrong number of inertias");
    for (std::size_t j = 0; j < mass.size(); ++j)
      m.inertias[j] = pin::Inertia(mass[j], lever[j], pin::Symmetric3(inertia[j]));
  }

  // Env kinematics on the plant (cfsr_gym.envs.measure.measure): the EE frame (parent joint, placement) and
  // the collision bodies' geometry frames (parent joint, placement), in the scene's body order.
  void set_kinematics(
    int ee_joint, const Eigen::Matrix4d & ee_placement, const std::vector<int> & geom_joints,
    const std::vector<Eigen::Matrix4d> & geom_placements)
  {
    auto se3 = [](const Eigen::Matrix4d & h) {
      return pin::SE3(Matrix3d(h.block<3, 3>(0, 0)), Vector3d(h.block<3, 1>(0, 3)));
    };
    if (ee_frame_ == 0)
    {
      ee_frame_ = plant.addFrame(pin::Frame(
        "cfsr_fast_ee", static_cast<pin::JointIndex>(ee_joint), 0, se3(ee_placement), pin::OP_FRAME));
      pd = Data(plant);
    }
    geom_joint_.clear();
    geom_place_.clear();
    for (std::size_t i = 0; i < geom_joints.size(); ++i)
    {
      geom_joint_.push_back(static_cast<pin::JointIndex>(geom_joints[i]));
      geom_place_.push_back(se3(geom_placements[i]));
    }
  }

  // [ee (3), ee_vel (3), manipulability, body placements (n_bodies x 16, row-major 4x4)] at (q, v):
  // pin.computeFrameJacobian (LOCAL_WORLD_ALIGNED), J[:3] v, sqrt(max(det(J_rot J_rot^T), 0)), oMi * placement.
  VectorXd kinematics(const VectorXd & q, const VectorXd & v)
  {
    if (ee_frame_ == 0)
      throw std::runtime_error("set_kinematics first");
    pin::Data::Matrix6x J = pin::Data::Matrix6x::Zero(6, plant.nv);
    pin::computeFrameJacobian<double, 0, pin::JointCollectionDefaultTpl, VectorXd, pin::Data::Matrix6x>(
      plant, pd, q, ee_frame_, pin::LOCAL_WORLD_ALIGNED, J);
    const pin::Frame & f = plant.frames[ee_frame_];
    const pin::SE3 oMf = pd.oMi[f.parentJoint] * f.placement;
    const long nb = static_cast<long>(geom_joint_.size());
    VectorXd out(7 + 16 * nb);
    out.head<3>() = oMf.translation();
    out.segment<3>(3) = J.topRows<3>() * v;
    const Eigen::Matrix<double, 6, Eigen::Dynamic> jr = J.rightCols(plant.nv - 3);
    const Eigen::Matrix<double, 6, 6> jj = jr * jr.transpose();
    out[6] = std::sqrt(std::max(jj.partialPivLu().determinant(), 0.0));
    for (long i = 0; i < nb; ++i)
    {
      const pin::SE3 m = pd.oMi[geom_joint_[i]] * geom_place_[i];
      const Eigen::Matrix4d h = m.toHomogeneousMatrix();
      for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c)
          out[7 + 16 * i + 4 * r + c] = h(r, c);
    }
    return out;
  }

  // kinematics(q_k, v) for every row q_k of Q (K, nq): (K, 7 + 16 n_bodies), row by row the same call
  // (the env's controller-rate keep-out check reads the body placements of a step's inner states).
  RowMat kinematics_batch(const Eigen::Ref<const RowMat> & Q, const VectorXd & v)
  {
    if (Q.cols() != plant.nq || v.size() != plant.nv)
      throw std::invalid_argument("kinematics_batch: Q must be (K, nq) and v (nv,)");
    RowMat out(Q.rows(), 7 + 16 * static_cast<long>(geom_joint_.size()));
    for (Eigen::Index k = 0; k < Q.rows(); ++k)
      out.row(k) = kinematics(Q.row(k).transpose(), v).transpose();
    return out;
  }

  // Seconds for n repetitions of one inner step's Pinocchio calls (4 ABA on the plant, CRBA and 2 RNEA on
  // the nominal model) at (q, v): the floor of FastLoop::step, for cfsr-bench.
  double time_calls(const VectorXd & q, const VectorXd & v, int n)
  {
    const auto t0 = std::chrono::steady_clock::now();
    double sink = 0.0;
    for (int i = 0; i < n; ++i)
    {
      for (int k = 0; k < 4; ++k)
        sink += call_aba(plant, pd, q, v, v)[0];
      sink += call_crba(nom, nd, q)(0, 0);
      sink += call_nle(nom, nd, q, v)[0];
      sink += call_nle(nom, nd, q, v)[0];
    }
    const auto t1 = std::chrono::steady_clock::now();
    return std::chrono::duration<double>(t1 - t0).count() + 0.0 * sink;
  }

  // Dynamics probes, for the equality checks against the Python bindings.
  VectorXd py_aba(bool which_plant, const RefV & q, const RefV & v, const RefV & tau)
  {
    return which_plant ? call_aba(plant, pd, q, v, tau) : call_aba(nom, nd, q, v, tau);
  }
  MatrixXd py_crba(bool which_plant, const RefV & q)
  {
    return which_plant ? call_crba(plant, pd, q) : call_crba(nom, nd, q);
  }
  VectorXd py_nle(bool which_plant, const RefV & q, const RefV & v)
  {
    return which_plant ? call_nle(plant, pd, q, v) : call_nle(nom, nd, q, v);
  }

  // One agent step; see the Python driver (cfsr_gym.simulation.ClosedLoop._step_fast) for the argument
  // layout. Returns (status, saturated_any, saturated_mask, flat outputs).
  py::tuple step(
    const RefV & q_in,
    const RefV & v_in,
    const RefV & ref_in,
    const Eigen::Ref<const RowMat> & blend,
    const RefV & integral_in,
    const RefV & deficit_in,
    const Eigen::Ref<const RowMat> & W,
    const RefV & prm,
    const Eigen::Ref<const RowMat> & dist,
    int dist_mode)
  {
    // The layout is the Python driver's (simulation.ClosedLoop._step_fast); checked here because the compute
    // runs without the GIL and without Eigen's asserts (NDEBUG), where a wrong size would read out of bounds.
    const long NQ = static_cast<long>(plant.nq);
    const long n = prm.size() > 23 ? static_cast<long>(prm[23]) : -1;
    if (q_in.size() != NQ || v_in.size() != NQ || ref_in.size() != 4 * NQ + 6 || integral_in.size() != NQ ||
        deficit_in.size() != 3 * NQ || prm.size() != 27 + NQ || W.rows() < 2 * NQ || W.cols() < 3 * NQ ||
        n < 1 || blend.rows() < 4 || blend.cols() < n + 1 || (dist_mode != 0 && (dist.rows() < n || dist.cols() != NQ)))
      throw std::invalid_argument("FastLoop.step: input sizes do not match the model (see ClosedLoop._step_fast)");
    if (plant.nq == PAPER_NQ)
      return step_impl<PAPER_NQ>(q_in, v_in, ref_in, blend, integral_in, deficit_in, W, prm, dist, dist_mode);
    return step_impl<Eigen::Dynamic>(q_in, v_in, ref_in, blend, integral_in, deficit_in, W, prm, dist, dist_mode);
  }

private:
  // NQ_T: the compile-time size of the generalized coordinates (PAPER_NQ or Eigen::Dynamic), NA_T the arm's.
  template <int NQ_T>
  py::tuple step_impl(
    const RefV & q_in,
    const RefV & v_in,
    const RefV & ref_in,
    const Eigen::Ref<const RowMat> & blend,
    const RefV & integral_in,
    const RefV & deficit_in,
    const Eigen::Ref<const RowMat> & W,
    const RefV & prm,
    const Eigen::Ref<const RowMat> & dist,
    int dist_mode)
  {
    // prm: 0 m_hat, 1 m0, 2 lo, 3 hi, 4 gain, 5 anti_windup, 6 c, 7 fmax, 8 nmax, 9 tmax,
    //      10 remaining, 11 used, 12 plant_fuel, 13 fuel_tol, 14 isp, 15 lever_arm, 16 g0,
    //      17 plant_dry_mass, 18 plant_unit_inertia, 19-21 plant_base_com, 22 dt, 23 n, 24 dct,
    //      25 agent_dt, 26 adaptation law (1 modified_error, 0 gradient)
    // Nothing between here and the output arrays touches a Python object (the inputs are Eigen views of
    // arrays the caller holds), so other Python threads run meanwhile: the native vector env
    // (cfsr_gym.envs.vector) steps its robots in threads and overlaps their compiled loops. One FastLoop
    // belongs to one env: calls on the same object from two threads at once are not supported.
    std::optional<py::gil_scoped_release> no_gil;
    no_gil.emplace();
    // Fixed-size vectors and matrices for the paper robot (no heap allocation in the inner loop), dynamic
    // ones for any other arm; the Pinocchio calls take them through Eigen::Ref without copies.
    using VecN = Eigen::Matrix<double, NQ_T, 1>;
    using MatN = Eigen::Matrix<double, NQ_T, NQ_T>;
    using Vec3N = Eigen::Matrix<double, NQ_T == Eigen::Dynamic ? Eigen::Dynamic : 3 * NQ_T, 1>;
    double mhat = prm[0];
    const bool modified = prm[26] != 0.0;
    const double m0 = prm[1], lo = prm[2], hi = prm[3], gain = prm[4];
    const bool anti_windup = prm[5] != 0.0;
    const double c = prm[6], fmax = prm[7], nmax = prm[8], tmax = prm[9];
    double remaining = prm[10], used = prm[11], plant_fuel = prm[12];
    const double fuel_tol = prm[13], isp = prm[14], lever_arm = prm[15], g0 = prm[16];
    const double dry = prm[17], unit = prm[18];
    const Vector3d base_com(prm[19], prm[20], prm[21]);
    const double dt = prm[22];
    const int n = static_cast<int>(prm[23]);
    const bool dct = prm[24] != 0.0;
    const int base_joint = 1;
    constexpr int NA_T = NQ_T == Eigen::Dynamic ? Eigen::Dynamic : NQ_T - 6;
    const int NQ = static_cast<int>(plant.nq), NA = NQ - 6;

    // --- reference.ReferenceGenerator.set_command: fold the finished step into the start point, then the
    // inner-step tables (ref_in = [q0, v0, v1, offset, cmd]; blend rows = t_k, sigma, sigma'/T, Sigma T)
    const double agent_dt = prm[25];
    VecN q0 = ref_in.segment(0, NQ) + (agent_dt * 0.5) * (ref_in.segment(NQ, NQ) + ref_in.segment(2 * NQ, NQ));
    q0.template head<6>() += ref_in.segment(3 * NQ, 6);
    const VecN v0 = ref_in.segment(2 * NQ, NQ);
    const VecN dv = ref_in.segment(3 * NQ + 6, NQ) - v0;
    RowMat Qr(n + 1, NQ), Vr(n + 1, NQ), Ar(n + 1, NQ);
    for (int k = 0; k <= n; ++k)
      for (int i = 0; i < NQ; ++i)
      {
        Qr(k, i) = q0[i] + blend(0, k) * v0[i] + blend(3, k) * dv[i];
        Vr(k, i) = v0[i] + blend(1, k) * dv[i];
        Ar(k, i) = blend(2, k) * dv[i];
      }

    auto set_plant_base = [&](double fuel) {
      const double mass = dry + std::max(fuel, 0.0);
      const Matrix3d rot = Matrix3d::Identity() * unit * mass;
      plant.inertias[base_joint] = pin::Inertia(mass, base_com, pin::Symmetric3(rot));
    };
    set_plant_base(plant_fuel);

    VecN q = q_in, v = v_in;
    Eigen::Matrix<double, 6, 1> offset = Eigen::Matrix<double, 6, 1>::Zero();
    VecN integral = integral_in;
    // controller.HInfController.deficit rows (e_dot, e, int e) and the per-coordinate gains
    VecN xd_ed = deficit_in.segment(0, NQ), xd_ee = deficit_in.segment(NQ, NQ),
         xd_ei = deficit_in.segment(2 * NQ, NQ), s_tilde = VecN::Zero(NQ);
    VecN g_l1(NQ), g_l2(NQ), g_ks(NQ);
    for (int i = 0; i < NQ; ++i)
    {
      g_l1[i] = W(NQ + i, NQ + i);
      g_l2[i] = W(NQ + i, 2 * NQ + i);
    }
    {
      // HInfController.k_s is the factor's real root, kv - L1 (controller._factor)
      for (int i = 0; i < NQ; ++i)
        g_ks[i] = prm[27 + i];
    }
    RowMat inner_q = RowMat::Constant(n, NQ, std::numeric_limits<double>::quiet_NaN());
    bool xd_any = (xd_ed.array() != 0.0).any() || (xd_ee.array() != 0.0).any() || (xd_ei.array() != 0.0).any();
    VecN tau = VecN::Zero(NQ), tau_unsat = VecN::Zero(NQ), e = VecN::Zero(NQ), s = VecN::Zero(NQ),
         effort = VecN::Zero(NQ), effort_max = VecN::Zero(NQ);
    Eigen::Array<bool, NQ_T, 1> sat_mask = Eigen::Array<bool, NQ_T, 1>::Constant(NQ, false);
    bool saturated_any = false;
    int status = 0, k_done = 0;
    double ctrl_force[3] = {0.0, 0.0, 0.0}, ctrl_torque[3] = {0.0, 0.0, 0.0};
    Vec3N x36(3 * NQ), r(3 * NQ);
    VecN wgen(NQ), ttot(NQ), k1v(NQ), k2v(NQ), k3v(NQ), k4v(NQ), k2q(NQ), k3q(NQ), k4q(NQ), qq(NQ);
    VecN vp(NQ), vm(NQ), hp(NQ);  // the velocities of the two RNEA calls, the first call's result
    MatN D0(NQ, NQ);

    for (int k = 0; k < n; ++k)
    {
      // --- reference
      VecN q_d = Qr.row(k).transpose();
      q_d.template head<6>() += offset;
      VecN qd_d = Vr.row(k).transpose();
      VecN qdd_d = Ar.row(k).transpose();
      // --- prepare (nominal model at the measured state)
      crba_into(nom, nd, q, D0);
      Trig tr{std::sin(q[3]), std::cos(q[3]), std::sin(q[4]), std::cos(q[4]), v[3], v[4], v[5]};
      Eigen::Matrix<double, 6, 1> off = Eigen::Matrix<double, 6, 1>::Zero();
      if (dct)
      {
        Eigen::Matrix<double, 6, 1> acc;
        if (!coupling_reference<NQ_T>(
              D0, q, v, tr, mhat, m0, c, tail_n<NA_T>(qd_d, NA), tail_n<NA_T>(qdd_d, NA), off, acc))
        {
          status = 1;
          break;
        }
        qd_d.template head<6>() += off;
        qdd_d.template head<6>() += acc;
      }
      // --- controller
      const bool base_actuated = !(remaining <= 0.0);
      e = q - q_d;
      const VecN edot = v - qd_d;
      x36 << edot, e, integral;
      r.noalias() = W * x36;
      const VecN a = qdd_d - head_n<NQ_T>(r, NQ);
      const VecN pe = segment_n<NQ_T>(r, NQ, NQ);
      const VecN qd_r = qd_d - pe;
      s = edot + pe;
      vp = v + qd_r;
      vm = v - qd_r;
      hp = call_nle(nom, nd, q, vp);
      const VecN cor = (hp - call_nle(nom, nd, q, vm)) * 0.25;
      tau.noalias() = D0 * a;
      tau += cor;
      const double dm = mhat - m0;
      // K_s = k D(m_0): the mass-dependent part acts on qddot_r (the plain law keeps k D_hat, on a)
      const VecN qdd_r = qdd_d - tail_n<NQ_T>(r, NQ);
      if (dm != 0.0)
      {
        double bt[6];
        base_term(tr, c, modified ? qdd_r : a, qd_r, bt);
        for (int i = 0; i < 6; ++i)
          tau[i] += dm * bt[i];
      }
      if (!base_actuated)
      {
        const MatN d = mass_matrix(D0, tr, dm, c);
        const Eigen::Matrix<double, 6, 6> dsc = d.template topLeftCorner<6, 6>();
        const Eigen::Matrix<double, 6, 1> sol = dsc.partialPivLu().solve(tau.template head<6>());
        tail_n<NA_T>(tau, NA) -= top_right_n<NA_T>(d, NA).transpose() * sol;
        tau.template head<6>().setZero();
      }
      tau_unsat = tau;
      VecN out = tau;
      bool sat_base = false, sat_joint = false;
      double f0 = tau[0], f1 = tau[1], f2 = tau[2];
      if (std::abs(f0) > fmax || std::abs(f1) > fmax || std::abs(f2) > fmax)
      {
        sat_base = true;
        f0 = std::min(std::max(f0, -fmax), fmax);
        f1 = std::min(std::max(f1, -fmax), fmax);
        f2 = std::min(std::max(f2, -fmax), fmax);
        out[0] = f0;
        out[1] = f1;
        out[2] = f2;
      }
      const double sz = tr.sz, cz = tr.cz, sy = tr.sy, cy = tr.cy;
      const double tz = tau[3], ty = tau[4], tx = tau[5];
      double nx = (sy * cz * tz + cz * tx) / cy - sz * ty;
      double ny = (sy * sz * tz + sz * tx) / cy + cz * ty;
      double nz = tz;
      if (std::abs(nx) > nmax || std::abs(ny) > nmax || std::abs(nz) > nmax)
      {
        sat_base = true;
        nx = std::min(std::max(nx, -nmax), nmax);
        ny = std::min(std::max(ny, -nmax), nmax);
        nz = std::min(std::max(nz, -nmax), nmax);
        out[3] = nz;
        out[4] = -sz * nx + cz * ny;
        out[5] = cz * cy * nx + sz * cy * ny - sy * nz;
      }
      double jmax = tau[6], jmin = tau[6];
      for (int i = 7; i < NQ; ++i)
      {
        // Python's max()/min() over the list: NaN-propagation follows the comparison order.
        if (tau[i] > jmax)
          jmax = tau[i];
        if (tau[i] < jmin)
          jmin = tau[i];
      }
      if (jmax > tmax || jmin < -tmax)
      {
        sat_joint = true;
        for (int i = 6; i < NQ; ++i)
          out[i] = std::min(std::max(out[i], -tmax), tmax);
      }
      double force[3] = {f0, f1, f2};
      double torque[3] = {nx, ny, nz};
      if (!base_actuated)
      {
        sat_base = true;
        for (int i = 0; i < 3; ++i)
          force[i] = torque[i] = 0.0;
      }
      sat_mask.setConstant(false);
      if (sat_base)
      {
        for (int i = 0; i < 3; ++i)
          sat_mask[i] = base_actuated ? (std::abs(tau[i]) > fmax) : true;
        for (int i = 3; i < 6; ++i)
          sat_mask[i] = true;
      }
      if (sat_joint)
        for (int i = 6; i < NQ; ++i)
          sat_mask[i] = std::abs(tau[i]) > tmax;
      // adaptation and integral
      if (modified)
      {
        // controller.HInfController._adapt_modified
        const bool frozen = anti_windup && (sat_base || sat_joint);
        const bool active = frozen && sat_mask.any();
        // reference.ReferenceGenerator.sampling_residual
        VecN rho_q(NQ), rho_v(NQ);
        const double cq = blend(3, k + 1) - blend(3, k) - dt * blend(1, k) - 0.5 * dt * dt * blend(2, k);
        const double cv = blend(1, k + 1) - blend(1, k) - dt * blend(2, k);
        for (int i = 0; i < NQ; ++i)
        {
          rho_q[i] = cq * dv[i];
          rho_v[i] = cv * dv[i];
        }
        const bool res = (rho_v.array() != 0.0).any();
        const VecN dtau = out - tau;
        const bool moving = active || res || (dtau.array() != 0.0).any() || xd_any;
        VecN sd(NQ), d(NQ);
        if (moving)
        {
          sd = xd_ed + g_l1.cwiseProduct(xd_ee) + g_l2.cwiseProduct(xd_ei);
          VecN rhs = dtau;
          if ((sd.array() != 0.0).any())
          {
            vp = v + sd;
            vm = v - sd;
            hp = call_nle(nom, nd, q, vp);
            const VecN ksd = g_ks.cwiseProduct(sd);
            rhs = dtau - (hp - call_nle(nom, nd, q, vm)) * 0.25 - D0 * ksd;
          }
          const MatN dh = mass_matrix(D0, tr, mhat - m0, c);
          Eigen::LLT<MatN> llt(dh);
          if (llt.info() != Eigen::Success)
          {
            status = 3;
            break;
          }
          d = llt.solve(rhs);
        }
        else
          sd = xd_ed;
        s_tilde = s - sd;
        if (gain > 0 && base_actuated)
        {
          const VecN x = moving ? VecN(qdd_r + d) : qdd_r;
          const VecN yv = qd_r + sd;
          double y[6];
          base_term(tr, c, x, yv, y);
          const double ys = y[0] * s_tilde[0] + y[1] * s_tilde[1] + y[2] * s_tilde[2] + y[3] * s_tilde[3] +
                            y[4] * s_tilde[4] + y[5] * s_tilde[5];
          const double m = mhat - gain * ys * dt;
          mhat = std::min(std::max(m, lo), hi);
        }
        if (moving)
        {
          const VecN cc = d - (g_l1.cwiseProduct(xd_ed) + g_l2.cwiseProduct(xd_ee));
          VecN n0 = xd_ed + cc * dt;
          VecN n1 = xd_ee + xd_ed * dt + cc * (0.5 * dt * dt);
          if (res)
          {
            n0 -= rho_v;
            n1 -= rho_q;
          }
          VecN n2(NQ);
          for (int i = 0; i < NQ; ++i)
            n2[i] = xd_ei[i] + ((active && sat_mask[i]) ? xd_ee[i] - e[i] : xd_ee[i]) * dt;
          const double mx = std::max(n0.cwiseAbs().maxCoeff(), std::max(n1.cwiseAbs().maxCoeff(), n2.cwiseAbs().maxCoeff()));
          if (mx > 1e-12)
          {
            xd_ed = n0;
            xd_ee = n1;
            xd_ei = n2;
            xd_any = true;
          }
          else
          {
            xd_ed.setZero();
            xd_ee.setZero();
            xd_ei.setZero();
            xd_any = false;
          }
        }
      }
      else if (gain > 0 && !(anti_windup && sat_base))
      {
        double y[6];
        base_term(tr, c, qdd_r, qd_r, y);
        const double ys = y[0] * s[0] + y[1] * s[1] + y[2] * s[2] + y[3] * s[3] + y[4] * s[4] + y[5] * s[5];
        const double m = mhat - gain * ys * dt;
        mhat = std::min(std::max(m, lo), hi);
      }
      if (anti_windup && (sat_base || sat_joint))
      {
        for (int i = 0; i < NQ; ++i)
          integral[i] = integral[i] + (sat_mask[i] ? 0.0 : e[i]) * dt;
      }
      else
        integral = integral + e * dt;
      tau = out;
      for (int i = 0; i < 3; ++i)
      {
        ctrl_force[i] = force[i];
        ctrl_torque[i] = torque[i];
      }
      // --- fuel
      const double ff = std::abs(force[0]) + std::abs(force[1]) + std::abs(force[2]);
      const double fn = std::abs(torque[0]) + std::abs(torque[1]) + std::abs(torque[2]);
      const double demand = (ff + fn / lever_arm) / (isp * g0) * dt;
      double scale = 1.0;
      if (demand > 0.0)
      {
        if (demand <= remaining)
        {
          remaining -= demand;
          used += demand;
        }
        else
        {
          scale = remaining / demand;
          used += remaining;
          remaining = 0.0;
        }
      }
      if (scale < 1.0)
      {
        for (int i = 0; i < 6; ++i)
          tau[i] *= scale;
        for (int i = 0; i < 3; ++i)
        {
          force[i] *= scale;
          torque[i] *= scale;
        }
      }
      if (plant_fuel - remaining >= fuel_tol)
      {
        set_plant_base(remaining);
        plant_fuel = remaining;
      }
      // --- disturbance (precomputed physical or generalized values, held over the inner step)
      if (dist_mode != 0)
      {
        wgen = dist.row(k).transpose();
        if (dist_mode == 1)
        {
          const double dsz = std::sin(q[3]), dcz = std::cos(q[3]);
          const double dsy = std::sin(q[4]), dcy = std::cos(q[4]);
          const double wx = wgen[3], wy = wgen[4], wzz = wgen[5];
          wgen[3] = wzz;
          wgen[4] = -dsz * wx + dcz * wy;
          wgen[5] = dcz * dcy * wx + dsz * dcy * wy - dsy * wzz;
        }
      }
      for (int i = 0; i < 3; ++i)
      {
        effort[i] = force[i];
        effort[3 + i] = torque[i];
      }
      tail_n<NA_T>(effort, NA) = tail_n<NA_T>(tau, NA);
      for (int i = 0; i < NQ; ++i)
      {
        const double ax = std::abs(effort[i]);
        // np.maximum: NaN propagates from either side
        if (std::isnan(ax) || ax > effort_max[i])
          effort_max[i] = ax;
      }
      saturated_any = saturated_any || sat_mask.any();
      // --- plant RK4 (dynamics.RobotModel.rk4_step)
      if (dist_mode != 0)
        ttot = tau + wgen;
      else
        ttot = tau;
      k1v = call_aba(plant, pd, q, v, ttot);
      const VecN & k1q = v;
      k2q = v + 0.5 * dt * k1v;
      qq = q + 0.5 * dt * k1q;
      k2v = call_aba(plant, pd, qq, k2q, ttot);
      k3q = v + 0.5 * dt * k2v;
      qq = q + 0.5 * dt * k2q;
      k3v = call_aba(plant, pd, qq, k3q, ttot);
      k4q = v + dt * k3v;
      qq = q + dt * k3q;
      k4v = call_aba(plant, pd, qq, k4q, ttot);
      const VecN q_new = q + dt / 6.0 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q);
      const VecN v_new = v + dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
      q = q_new;
      v = v_new;
      inner_q.row(k) = q.transpose();
      // --- reference advance
      if (dct)
        offset += dt * off;
      k_done = k + 1;
    }

    // --- end of the agent step: plant inertia, reference and coupling outputs at the final state
    VecN q_d_end = Qr.row(n).transpose();
    VecN qd_d_end = Vr.row(n).transpose();
    VectorXd cw = VectorXd::Zero(6), cv = VectorXd::Zero(6);
    if (status == 0)
    {
      if (plant_fuel != remaining)
      {
        set_plant_base(remaining);
        plant_fuel = remaining;
      }
      q_d_end.template head<6>() += offset;
      const bool finite = q.allFinite() && v.allFinite();
      if (!finite)
        status = 2;
      else
      {
        if (dct)
        {
          crba_into(nom, nd, q, D0);
          Trig tr{std::sin(q[3]), std::cos(q[3]), std::sin(q[4]), std::cos(q[4]), v[3], v[4], v[5]};
          Eigen::Matrix<double, 6, 1> vel, acc;
          const Eigen::Matrix<double, NA_T, 1> th = tail_n<NA_T>(qd_d_end, NA);
          if (!coupling_reference<NQ_T>(D0, q, v, tr, mhat, m0, c, th, th, vel, acc))
            status = 1;
          else
            qd_d_end.template head<6>() += vel;
        }
        if (status == 0)
        {
          const VecN acc = call_aba(plant, pd, q, v, tau);
          VecN a = VecN::Zero(NQ);
          tail_n<NA_T>(a, NA) = tail_n<NA_T>(acc, NA);
          cw = -call_rnea(plant, pd, q, v, a).template head<6>();
          MatN d(NQ, NQ);
          crba_into(plant, pd, q, d);
          const Eigen::Matrix<double, 6, 6> dsc = d.template topLeftCorner<6, 6>();
          const Eigen::Matrix<double, 6, 1> rhs =
            top_right_n<NA_T>(d, NA) * tail_n<NA_T>(v, NA);
          cv = -dsc.partialPivLu().solve(rhs);
        }
      }
    }
    no_gil.reset();  // the GIL again: Python objects from here on
    VectorXd scal(12);
    scal << mhat, remaining, used, plant_fuel, plant.inertias[base_joint].mass(), double(k_done),
      ctrl_force[0], ctrl_force[1], ctrl_force[2], ctrl_torque[0], ctrl_torque[1], ctrl_torque[2];
    py::array_t<bool> sat_out(NQ);
    for (int i = 0; i < NQ; ++i)
      sat_out.mutable_at(i) = sat_mask[i];
    // one flat array (the Python side slices it): q, v, offset, integral, scal, tau, effort, effort_max, e,
    // s, tau_unsat, q_d_end, qd_d_end (nq each but offset 6), coupling wrench and velocity (6 each), the
    // reference's q0 and dv, the deficit rows and s~ (nq each), then the tables (simulation._flat_slices)
    VectorXd flat(17 * NQ + 12 + 3 * 6 + 3 * NQ * (n + 1) + NQ * n);
    flat << q, v, offset, integral, scal, tau, effort, effort_max, e, s, tau_unsat, q_d_end, qd_d_end, cw, cv, q0,
      dv, xd_ed, xd_ee, xd_ei, s_tilde, Qr.reshaped<Eigen::RowMajor>(), Vr.reshaped<Eigen::RowMajor>(),
      Ar.reshaped<Eigen::RowMajor>(), inner_q.reshaped<Eigen::RowMajor>();
    return py::make_tuple(status, saturated_any, sat_out, flat);
  }

  // controller.HInfController._base_term: D_u x + C_u y (6 base entries, unit base mass).
  template <class VX, class VY>
  static void base_term(const Trig & t, double c, const VX & x, const VY & y, double out[6])
  {
    const double sz = t.sz, cz = t.cz, sy = t.sy, cy = t.cy, wz = t.wz, wy = t.wy, vx = t.vx;
    const double xz = x[3], xy = x[4], xx = x[5];
    const double yz = y[3], yy = y[4], yx = y[5];
    double w0 = -sz * xy + cz * cy * xx;
    double w1 = cz * xy + sz * cy * xx;
    double w2 = xz - sy * xx;
    w0 += 0.5 * (-cz * wz * yy + (-sz * wz * cy - cz * sy * wy) * yx);
    w1 += 0.5 * (-sz * wz * yy + (cz * wz * cy - sz * sy * wy) * yx);
    w2 += 0.5 * (-cy * wy * yx);
    w0 += 0.5 * (-cz * yz * wy + (-sz * yz * cy - cz * sy * yy) * vx);
    w1 += 0.5 * (-sz * yz * wy + (cz * yz * cy - sz * sy * yy) * vx);
    w2 += 0.5 * (-cy * yy * vx);
    out[0] = x[0];
    out[1] = x[1];
    out[2] = x[2];
    out[3] = c * w2;
    out[4] = c * (-sz * w0 + cz * w1);
    out[5] = c * (cz * cy * w0 + sz * cy * w1 - sy * w2);
  }

  // controller.HInfController.mass_matrix
  template <class M>
  static M mass_matrix(const M & D0, const Trig & t, double dm, double c)
  {
    M d = D0;
    if (dm != 0.0)
    {
      const Matrix3d e = euler_e(t.sz, t.cz, t.sy, t.cy);
      for (int i = 0; i < 3; ++i)
        d(i, i) += dm;
      const Matrix3d ete = e.transpose() * e;
      d.template block<3, 3>(3, 3) += (dm * c) * ete;
    }
    return d;
  }

  // controller.HInfController.coupling_reference: (K theta_dot, d/dt(K theta_dot)); false if D_sc is not
  // positive definite.
  template <int NQ_T, class MD, class VQ, class VT, class VTT>
  bool coupling_reference(
    const MD & D0, const VQ & q, const VQ & v, const Trig & t, double mhat, double m0, double c,
    const VT & theta_dot, const VTT & theta_ddot, Eigen::Matrix<double, 6, 1> & vel,
    Eigen::Matrix<double, 6, 1> & acc)
  {
    constexpr int NA_T = NQ_T == Eigen::Dynamic ? Eigen::Dynamic : NQ_T - 6;
    const int NA = static_cast<int>(D0.cols()) - 6;
    const double h = 1e-7;
    Eigen::Matrix<double, 6, 6> d_sc = D0.template topLeftCorner<6, 6>();
    const Eigen::Matrix<double, 6, NA_T> d_scm = top_right_n<NA_T>(D0, NA);
    const Eigen::Matrix<double, NQ_T, 1> qh = q + h * v;
    MD Dh(D0.rows(), D0.cols());
    crba_into(nom, nd, qh, Dh);
    Eigen::Matrix<double, 6, NQ_T> ddot = (Dh.template topRows<6>() - D0.template topRows<6>()) * (1.0 / h);
    const double dm = mhat - m0;
    if (dm != 0.0)
    {
      const double sz = t.sz, cz = t.cz, sy = t.sy, cy = t.cy, wz = t.wz, wy = t.wy;
      const Matrix3d e = euler_e(sz, cz, sy, cy);
      Matrix3d edot;
      edot << 0.0, -cz * wz, -sz * wz * cy - cz * sy * wy, 0.0, -sz * wz, cz * wz * cy - sz * sy * wy, 0.0,
        0.0, -cy * wy;
      d_sc(0, 0) += dm;
      d_sc(1, 1) += dm;
      d_sc(2, 2) += dm;
      const Matrix3d ete0 = e.transpose() * e;
      d_sc.block<3, 3>(3, 3) += (dm * c) * ete0;
      const Matrix3d eted = e.transpose() * edot;
      const Matrix3d ete = (dm * c) * eted;
      const Matrix3d sym = ete + ete.transpose();
      ddot.template block<3, 3>(3, 3) += sym;
    }
    Eigen::Matrix<double, 6, 6> l;
    if (!cholesky(d_sc, l))
      return false;
    const Eigen::Matrix<double, 6, 1> b1 = d_scm * theta_dot;
    vel = -chol_solve(l, b1);
    const Eigen::Matrix<double, 6, 1> b2 =
      d_scm * theta_ddot + ddot.template leftCols<6>() * vel + right_cols_n<NA_T>(ddot, NA) * theta_dot;
    acc = -chol_solve(l, b2);
    return true;
  }
};

// Broad phase of cfsr_gym.collision.CollisionScene for the current placements, in one call: body AABBs
// (CollisionScene._body_aabbs), body-object AABB overlaps (check), body-object distance lower bounds
// (_lower_bounds), self-pair overlaps (check) and self-pair lower bounds (self_distances). The scene's
// constants are copied once, at construction.
class SceneBounds
{
  RowMat half_, obj_lo_, obj_hi_, obj_center_;
  VectorXd is_cyl_, body_radius_, obj_radius_;
  Eigen::Matrix<long, Eigen::Dynamic, 2, Eigen::RowMajor> pairs_;
  double eps_;

public:
  SceneBounds(
    const RowMat & half, const VectorXd & is_cyl, const VectorXd & body_radius, const RowMat & obj_lo,
    const RowMat & obj_hi, const RowMat & obj_center, const VectorXd & obj_radius,
    const Eigen::Matrix<long, Eigen::Dynamic, 2, Eigen::RowMajor> & pairs, double eps)
  : half_(half), obj_lo_(obj_lo), obj_hi_(obj_hi), obj_center_(obj_center), is_cyl_(is_cyl),
    body_radius_(body_radius), obj_radius_(obj_radius), pairs_(pairs), eps_(eps)
  {
  }

  // T: (nb, 16) row-major 4x4 placements. Returns None if T is not finite, else
  // (lo, hi, overlap, lower, self_overlap, self_lower).
  py::object bounds(const Eigen::Ref<const RowMat> & T) const
  {
    if (!T.allFinite())
      return py::none();
    const long nb = T.rows(), no = obj_lo_.rows(), np_ = pairs_.rows();
    RowMat lo(nb, 3), hi(nb, 3), ctr(nb, 3);
    for (long i = 0; i < nb; ++i)
    {
      const auto t = T.row(i);
      for (int r = 0; r < 3; ++r)
      {
        double h = 0.0;
        h += std::abs(t[4 * r + 0]) * half_(i, 0);
        h += std::abs(t[4 * r + 1]) * half_(i, 1);
        h += std::abs(t[4 * r + 2]) * half_(i, 2);
        if (is_cyl_[i] != 0.0)
        {
          const double a = t[4 * r + 2];
          const double cyl = half_(i, 0) * std::sqrt(std::max(1.0 - a * a, 0.0)) + half_(i, 2) * std::abs(a);
          h = std::min(h, cyl);
        }
        const double c = t[4 * r + 3];
        ctr(i, r) = c;
        lo(i, r) = c - h;
        hi(i, r) = c + h;
      }
    }
    py::array_t<bool> overlap({nb, no});
    RowMat lower(nb, no);
    auto ov = overlap.mutable_unchecked<2>();
    for (long i = 0; i < nb; ++i)
      for (long k = 0; k < no; ++k)
      {
        bool o = true;
        double g2 = 0.0, d2 = 0.0;
        for (int j = 0; j < 3; ++j)
        {
          o = o && (lo(i, j) <= obj_hi_(k, j) + eps_) && (obj_lo_(k, j) <= hi(i, j) + eps_);
          const double gap = std::max(std::max(lo(i, j) - obj_hi_(k, j), obj_lo_(k, j) - hi(i, j)), 0.0);
          g2 += gap * gap;
          const double dc = ctr(i, j) - obj_center_(k, j);
          d2 += dc * dc;
        }
        ov(i, k) = o;
        const double sphere = std::sqrt(d2) - body_radius_[i] - obj_radius_[k];
        lower(i, k) = std::max(std::max(sphere, std::sqrt(g2)), 0.0);
      }
    py::array_t<bool> self_ov(np_);
    VectorXd self_lower(np_);
    auto sv = self_ov.mutable_unchecked<1>();
    for (long n = 0; n < np_; ++n)
    {
      const long a = pairs_(n, 0), b = pairs_(n, 1);
      bool o = true;
      double d2 = 0.0, sep = -std::numeric_limits<double>::infinity();
      for (int j = 0; j < 3; ++j)
      {
        o = o && (lo(a, j) <= hi(b, j) + eps_) && (lo(b, j) <= hi(a, j) + eps_);
        const double dc = ctr(a, j) - ctr(b, j);
        d2 += dc * dc;
        sep = std::max(sep, std::max(lo(a, j) - hi(b, j), lo(b, j) - hi(a, j)));
      }
      sv(n) = o;
      const double d = std::sqrt(d2) - body_radius_[a] - body_radius_[b];
      self_lower[n] = std::max(std::max(d, sep), 0.0);
    }
    return py::make_tuple(lo, hi, overlap, lower, self_ov, self_lower);
  }
};

// Batched forward kinematics of the planner's population (cfsr_gym.kinematics.BatchKinematics._chain and
// point_jacobian at the end effector), one configuration after the other in plain Eigen: the base rotation
// R_z R_y R_x of the Z-Y-X angles, each arm joint's R_j = (R_parent P_j) Rodrigues(axis_j, q_j) and
// p_j = p_parent + R_parent t_j, the EE point p_ee_joint + R_ee_joint offset, and the LOCAL_WORLD_ALIGNED EE
// Jacobian over (base position, Euler rates, arm joints). The numpy path stays the reference
// (tests/test_fastpath.py checks the two within 1e-12); the products here are summed in Eigen's order, not
// numpy's, so the last bits may differ.
class BatchChain
{
public:
  BatchChain(
    const std::vector<int> & parents, const std::vector<Matrix3d> & placement_rot,
    const std::vector<Vector3d> & placement_pos, const std::vector<Vector3d> & axes,
    const std::vector<int> & idx_q, int ee_joint, const Vector3d & ee_offset, int nq)
  : parents_(parents), prot_(placement_rot), ppos_(placement_pos), idx_q_(idx_q), ee_joint_(ee_joint),
    ee_offset_(ee_offset), nq_(nq)
  {
    nj_ = static_cast<int>(parents.size());
    if (
      nj_ < 2 || static_cast<int>(placement_rot.size()) != nj_ || static_cast<int>(placement_pos.size()) != nj_
      || static_cast<int>(axes.size()) != nj_ || static_cast<int>(idx_q.size()) != nj_ || ee_joint < 1
      || ee_joint >= nj_)
      throw std::invalid_argument("BatchChain: parents, placements, axes and idx_q need one entry per joint");
    for (int j = 2; j < nj_; ++j)
    {
      if (parents[j] < 1 || parents[j] >= j || idx_q[j] < 6 || idx_q[j] >= nq)
        throw std::invalid_argument("BatchChain: joint " + std::to_string(j) + " has a bad parent or q index");
      const Vector3d & a = axes[j];
      Matrix3d k;
      k << 0.0, -a.z(), a.y(), a.z(), 0.0, -a.x(), -a.y(), a.x(), 0.0;
      k_.push_back(k);
      k2_.push_back(k * k);
    }
    axes_ = axes;
  }

  // rots (n_joints, N, 3, 3), poss (n_joints, N, 3) and the EE points (N, 3) of the rows of q (N, nq).
  py::tuple forward(const Eigen::Ref<const RowMat> & q) const
  {
    check(q);
    const long n = q.rows();
    py::array_t<double> rots({static_cast<long>(nj_), n, 3L, 3L});
    py::array_t<double> poss({static_cast<long>(nj_), n, 3L});
    py::array_t<double> ee({n, 3L});
    double * r = rots.mutable_data();
    double * p = poss.mutable_data();
    double * e = ee.mutable_data();
    std::vector<Matrix3d> rj(nj_);
    std::vector<Vector3d> pj(nj_);
    for (long i = 0; i < n; ++i)
    {
      chain(q.row(i), rj, pj);
      for (int j = 0; j < nj_; ++j)
      {
        Eigen::Map<Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(r + ((j * n + i) * 9)) = rj[j];
        Eigen::Map<Vector3d>(p + ((j * n + i) * 3)) = pj[j];
      }
      Eigen::Map<Vector3d>(e + i * 3) = pj[ee_joint_] + rj[ee_joint_] * ee_offset_;
    }
    return py::make_tuple(rots, poss, ee);
  }

  // EE Jacobians (N, 6, nq) of the rows of q (BatchKinematics.ee_jacobian).
  py::array_t<double> ee_jacobian(const Eigen::Ref<const RowMat> & q) const
  {
    check(q);
    const long n = q.rows();
    py::array_t<double> out({n, 6L, static_cast<long>(nq_)});
    double * o = out.mutable_data();
    std::fill(o, o + n * 6 * nq_, 0.0);
    std::vector<Matrix3d> rj(nj_);
    std::vector<Vector3d> pj(nj_);
    for (long i = 0; i < n; ++i)
    {
      chain(q.row(i), rj, pj);
      Eigen::Map<RowMat> jac(o + i * 6 * nq_, 6, nq_);
      const Vector3d pe = pj[ee_joint_] + rj[ee_joint_] * ee_offset_;
      const double sz = std::sin(q(i, 3)), cz = std::cos(q(i, 3)), sy = std::sin(q(i, 4)), cy = std::cos(q(i, 4));
      const Vector3d e_rate[3] = {Vector3d(0.0, 0.0, 1.0), Vector3d(-sz, cz, 0.0), Vector3d(cz * cy, sz * cy, -sy)};
      const Vector3d rel = pe - q.row(i).segment<3>(0).transpose();
      for (int k = 0; k < 3; ++k)
      {
        jac(k, k) = 1.0;
        jac.block<3, 1>(0, 3 + k) = e_rate[k].cross(rel);
        jac.block<3, 1>(3, 3 + k) = e_rate[k];
      }
      for (int j = 2; j <= ee_joint_; ++j)
      {
        const Vector3d z = rj[j] * axes_[j];
        jac.block<3, 1>(0, 4 + j) = z.cross(pe - pj[j]);
        jac.block<3, 1>(3, 4 + j) = z;
      }
    }
    return out;
  }

private:
  void check(const Eigen::Ref<const RowMat> & q) const
  {
    if (q.cols() != nq_)
      throw std::invalid_argument("BatchChain: q must have " + std::to_string(nq_) + " columns");
  }

  template <typename Row>
  void chain(const Row & q, std::vector<Matrix3d> & rj, std::vector<Vector3d> & pj) const
  {
    rj[0].setIdentity();
    pj[0].setZero();
    const double sz = std::sin(q(3)), cz = std::cos(q(3)), sy = std::sin(q(4)), cy = std::cos(q(4));
    const double sx = std::sin(q(5)), cx = std::cos(q(5));
    rj[1] << cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx, sz * cy, sz * sy * sx + cz * cx,
      sz * sy * cx - cz * sx, -sy, cy * sx, cy * cx;
    pj[1] = Vector3d(q(0), q(1), q(2));
    for (int j = 2; j < nj_; ++j)
    {
      const int par = parents_[j];
      const double th = q(idx_q_[j]);
      const Matrix3d rod = Matrix3d::Identity() + std::sin(th) * k_[j - 2] + (1.0 - std::cos(th)) * k2_[j - 2];
      pj[j] = pj[par] + rj[par] * ppos_[j];
      rj[j] = (rj[par] * prot_[j]) * rod;
    }
  }

  std::vector<int> parents_;
  std::vector<Matrix3d> prot_;
  std::vector<Vector3d> ppos_;
  std::vector<Vector3d> axes_;
  std::vector<int> idx_q_;
  std::vector<Matrix3d> k_, k2_;
  int ee_joint_;
  Vector3d ee_offset_;
  int nq_;
  int nj_ = 0;
};

} // namespace

PYBIND11_MODULE(_fastloop, m)
{
  m.doc() = "Compiled inner loop of cfsr_gym.simulation.ClosedLoop (see fastloop.cpp)";
  m.attr("PINOCCHIO_VERSION") = PINOCCHIO_VERSION;
  py::class_<FastLoop>(m, "FastLoop")
    .def(
      py::init<
        const std::vector<int> &, const std::vector<int> &, const std::vector<Eigen::Matrix4d> &,
        const std::vector<Vector3d> &>(),
      py::arg("kinds"), py::arg("parents"), py::arg("placements"), py::arg("axes"))
    .def("set_inertias", &FastLoop::set_inertias)
    .def("aba", &FastLoop::py_aba)
    .def("crba", &FastLoop::py_crba)
    .def("nle", &FastLoop::py_nle)
    .def("step", &FastLoop::step)
    .def("set_kinematics", &FastLoop::set_kinematics)
    .def("kinematics", &FastLoop::kinematics)
    .def("kinematics_batch", &FastLoop::kinematics_batch)
    .def("time_calls", &FastLoop::time_calls);
  py::class_<SceneBounds>(m, "SceneBounds")
    .def(py::init<
         const RowMat &, const VectorXd &, const VectorXd &, const RowMat &, const RowMat &, const RowMat &,
         const VectorXd &, const Eigen::Matrix<long, Eigen::Dynamic, 2, Eigen::RowMajor> &, double>())
    .def("bounds", &SceneBounds::bounds);
  py::class_<BatchChain>(m, "BatchChain")
    .def(
      py::init<
        const std::vector<int> &, const std::vector<Matrix3d> &, const std::vector<Vector3d> &,
        const std::vector<Vector3d> &, const std::vector<int> &, int, const Vector3d &, int>(),
      py::arg("parents"), py::arg("placement_rot"), py::arg("placement_pos"), py::arg("axes"),
      py::arg("idx_q"), py::arg("ee_joint"), py::arg("ee_offset"), py::arg("nq"))
    .def("forward", &BatchChain::forward)
    .def("ee_jacobian", &BatchChain::ee_jacobian);
}
