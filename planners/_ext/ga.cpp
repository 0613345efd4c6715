// Element arithmetic of the planner's NSGA-II operators (planners/ga.py): SBX, polynomial mutation, the
// crowding distance and the binary tournament's comparisons, each a transcription of the numpy version next
// to it in ga.py, which is itself pymoo 0.6.2's operator element for element.
//
// What stays in numpy: every random draw (the caller draws from its numpy Generator, in pymoo's order, and
// passes the numbers in), every power (np.power's float64 loop is not libm's pow on every CPU: numpy uses
// its own SIMD kernels where the CPU has them), the final sums over objectives and the sorts whose ties
// numpy breaks its own way. What moves here is the rest: comparisons, masks, + - * / and the gathers and
// scatters between them, in the same order as numpy evaluates them (IEEE double, no contraction into FMA:
// setup.py compiles with -ffp-contract=off), so the results are numpy's bit for bit. tests/test_planner_ga.py
// checks the whole loop against pymoo's NSGA2.

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>
#include <vector>

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

namespace py = pybind11;

namespace {

using Arr = py::array_t<double, py::array::c_style | py::array::forcecast>;
using BArr = py::array_t<bool, py::array::c_style | py::array::forcecast>;

void need(bool ok, const char * what)
{
  if (!ok)
    throw std::invalid_argument(what);
}

// numpy's clip of one float: max then min, NaN kept (_NPY_CLIP with _NPY_MAX/_NPY_MIN).
inline double clip(double x, double lo, double hi)
{
  const double a = std::isnan(x) ? x : (x > lo ? x : lo);
  return std::isnan(a) ? a : (a < hi ? a : hi);
}

// The (2, k) array of two equally long rows.
Arr two_rows(const std::vector<double> & a, const std::vector<double> & b)
{
  const py::ssize_t k = static_cast<py::ssize_t>(a.size());
  Arr out({py::ssize_t(2), k});
  std::copy(a.begin(), a.end(), out.mutable_data());
  std::copy(b.begin(), b.end(), out.mutable_data() + k);
  return out;
}

// ---------------------------------------------------------------------------------------------------- SBX
// sbx_prepare(X (2, m, n), xl, xu, r (m, n)) -> (cross (m, n), B (2, k)): the crossed entries (r < 0.5, the
// parents more than 1e-14 apart, the variable's box not a point) and, over them in row-major order, the
// arguments of the two betaq calls, 1 + 2 (y1 - lo) / delta and 1 + 2 (hi - y2) / delta.
py::tuple sbx_prepare(const Arr & X, const Arr & xl, const Arr & xu, const Arr & r)
{
  need(X.ndim() == 3 && X.shape(0) == 2 && r.ndim() == 2, "sbx_prepare: X (2, m, n), r (m, n)");
  const py::ssize_t m = X.shape(1), n = X.shape(2);
  need(r.shape(0) == m && r.shape(1) == n && xl.size() == n && xu.size() == n, "sbx_prepare: sizes");
  const double *x0 = X.data(), *x1 = X.data() + m * n, *pr = r.data(), *lo = xl.data(), *hi = xu.data();
  BArr cross({m, n});
  bool * c = cross.mutable_data();
  std::vector<double> b1, b2;
  for (py::ssize_t i = 0; i < m; ++i)
    for (py::ssize_t j = 0; j < n; ++j)
    {
      const py::ssize_t e = i * n + j;
      const bool on = pr[e] < 0.5 && !(std::abs(x0[e] - x1[e]) <= 1.0e-14) && !(lo[j] == hi[j]);
      c[e] = on;
      if (!on)
        continue;
      const double p1 = x0[e], p2 = x1[e];
      const bool sm = p1 < p2;
      const double y1 = sm ? p1 : p2, y2 = sm ? p2 : p1;
      const double delta = y2 - y1;
      b1.push_back(1.0 + (2.0 * (y1 - lo[j])) / delta);
      b2.push_back(1.0 + (2.0 * (hi[j] - y2)) / delta);
    }
  return py::make_tuple(cross, two_rows(b1, b2));
}

// sbx_bases(P (2, k) = B ** -(eta + 1), rand (k)) -> (U, V) (2, k): alpha = 2 - P, U = rand alpha,
// V = 1 / (2 - rand alpha): the bases of betaq's two powers.
py::tuple sbx_bases(const Arr & P, const Arr & rand)
{
  need(P.ndim() == 2 && P.shape(0) == 2 && rand.size() == P.shape(1), "sbx_bases: P (2, k), rand (k)");
  const py::ssize_t k = P.shape(1);
  Arr U({py::ssize_t(2), k}), V({py::ssize_t(2), k});
  const double *p = P.data(), *u = rand.data();
  double *pu = U.mutable_data(), *pv = V.mutable_data();
  for (py::ssize_t h = 0; h < 2; ++h)
    for (py::ssize_t e = 0; e < k; ++e)
    {
      const double alpha = 2.0 - p[h * k + e];
      pu[h * k + e] = u[e] * alpha;
      pv[h * k + e] = 1.0 / (2.0 - u[e] * alpha);
    }
  return py::make_tuple(U, V);
}

// sbx_finish(X, xl, xu, cross, P, rand, PU = U ** (1 / (eta + 1)), PV, rb (k)) -> the offspring (2, m, n),
// clipped to the box: betaq = PU where rand <= 1 / alpha, PV where rand > 1 / alpha, else 0; the children
// 0.5 ((y1 + y2) -/+ betaq delta), exchanged where (rb < 0.5) xor (p1 > p2).
Arr sbx_finish(
  const Arr & X, const Arr & xl, const Arr & xu, const BArr & cross, const Arr & P, const Arr & rand,
  const Arr & PU, const Arr & PV, const Arr & rb)
{
  need(X.ndim() == 3 && X.shape(0) == 2, "sbx_finish: X (2, m, n)");
  const py::ssize_t m = X.shape(1), n = X.shape(2), k = rand.size();
  need(cross.size() == m * n && xl.size() == n && xu.size() == n && P.size() == 2 * k && PU.size() == 2 * k &&
         PV.size() == 2 * k && rb.size() == k,
       "sbx_finish: sizes");
  const double *x0 = X.data(), *x1 = X.data() + m * n, *lo = xl.data(), *hi = xu.data();
  const double *p = P.data(), *u = rand.data(), *pu = PU.data(), *pv = PV.data(), *b = rb.data();
  const bool * c = cross.data();
  Arr Q({py::ssize_t(2), m, n});
  double *q0 = Q.mutable_data(), *q1 = Q.mutable_data() + m * n;
  py::ssize_t at = 0;
  auto betaq = [&](py::ssize_t h, py::ssize_t e) {
    const double lim = 1.0 / (2.0 - p[h * k + e]);
    return u[e] <= lim ? pu[h * k + e] : (u[e] > lim ? pv[h * k + e] : 0.0);
  };
  for (py::ssize_t i = 0; i < m; ++i)
    for (py::ssize_t j = 0; j < n; ++j)
    {
      const py::ssize_t e = i * n + j;
      double a = x0[e], z = x1[e];
      if (c[e])
      {
        need(at < k, "sbx_finish: more crossed entries than draws");
        const double p1 = x0[e], p2 = x1[e];
        const bool sm = p1 < p2;
        const double y1 = sm ? p1 : p2, y2 = sm ? p2 : p1;
        const double delta = y2 - y1;
        const double c1 = 0.5 * ((y1 + y2) - betaq(0, at) * delta);
        const double c2 = 0.5 * ((y1 + y2) + betaq(1, at) * delta);
        const double child1 = sm ? c1 : c2, child2 = sm ? c2 : c1;
        const bool swap = (b[at] < 0.5) != (p1 > p2);
        a = swap ? child2 : child1;
        z = swap ? child1 : child2;
        ++at;
      }
      q0[e] = clip(a, lo[j], hi[j]);
      q1[e] = clip(z, lo[j], hi[j]);
    }
  need(at == k, "sbx_finish: fewer crossed entries than draws");
  return Q;
}

// ------------------------------------------------------------------------------------ polynomial mutation
// pm_prepare(X (m, n), xl, xu, r (m, n), prob) -> (mut (m, n), A (2, k)): the mutated entries (r < prob, the
// box not a point) and, over them in row-major order, 1 - delta1 and 1 - delta2 (the bases of the inner
// powers), delta1 = (x - lo) / span, delta2 = (hi - x) / span.
py::tuple pm_prepare(const Arr & X, const Arr & xl, const Arr & xu, const Arr & r, double prob)
{
  need(X.ndim() == 2 && r.ndim() == 2, "pm_prepare: X (m, n), r (m, n)");
  const py::ssize_t m = X.shape(0), n = X.shape(1);
  need(r.shape(0) == m && r.shape(1) == n && xl.size() == n && xu.size() == n, "pm_prepare: sizes");
  const double *x = X.data(), *pr = r.data(), *lo = xl.data(), *hi = xu.data();
  BArr mut({m, n});
  bool * mu = mut.mutable_data();
  std::vector<double> a1, a2;
  for (py::ssize_t i = 0; i < m; ++i)
    for (py::ssize_t j = 0; j < n; ++j)
    {
      const py::ssize_t e = i * n + j;
      const bool on = pr[e] < prob && !(lo[j] == hi[j]);
      mu[e] = on;
      if (!on)
        continue;
      const double span = hi[j] - lo[j];
      a1.push_back(1.0 - (x[e] - lo[j]) / span);
      a2.push_back(1.0 - (hi[j] - x[e]) / span);
    }
  return py::make_tuple(mut, two_rows(a1, a2));
}

// pm_bases(PA (2, k) = A ** (eta + 1), rand (k)) -> (2, k): the outer powers' bases
// 2 rand + (1 - 2 rand) PA[0] and 2 (1 - rand) + 2 (rand - 0.5) PA[1].
Arr pm_bases(const Arr & PA, const Arr & rand)
{
  need(PA.ndim() == 2 && PA.shape(0) == 2 && rand.size() == PA.shape(1), "pm_bases: PA (2, k), rand (k)");
  const py::ssize_t k = PA.shape(1);
  Arr out({py::ssize_t(2), k});
  const double *pa = PA.data(), *u = rand.data();
  double * o = out.mutable_data();
  for (py::ssize_t e = 0; e < k; ++e)
  {
    o[e] = 2.0 * u[e] + (1.0 - 2.0 * u[e]) * pa[e];
    o[k + e] = 2.0 * (1.0 - u[e]) + 2.0 * (u[e] - 0.5) * pa[k + e];
  }
  return out;
}

// pm_finish(X, xl, xu, mut, rand, PB = bases ** (1 / (eta + 1))) -> the mutated X: x + d span with
// d = PB[0] - 1 where rand <= 0.5, else 1 - PB[1], clipped to [lo, hi]; then every entry clipped to the box.
Arr pm_finish(const Arr & X, const Arr & xl, const Arr & xu, const BArr & mut, const Arr & rand, const Arr & PB)
{
  need(X.ndim() == 2, "pm_finish: X (m, n)");
  const py::ssize_t m = X.shape(0), n = X.shape(1), k = rand.size();
  need(mut.size() == m * n && xl.size() == n && xu.size() == n && PB.size() == 2 * k, "pm_finish: sizes");
  const double *x = X.data(), *lo = xl.data(), *hi = xu.data(), *u = rand.data(), *pb = PB.data();
  const bool * mu = mut.data();
  Arr out({m, n});
  double * o = out.mutable_data();
  py::ssize_t at = 0;
  for (py::ssize_t i = 0; i < m; ++i)
    for (py::ssize_t j = 0; j < n; ++j)
    {
      const py::ssize_t e = i * n + j;
      double v = x[e];
      if (mu[e])
      {
        need(at < k, "pm_finish: more mutated entries than draws");
        const double span = hi[j] - lo[j];
        const double d1 = pb[at] - 1.0, d2 = 1.0 - pb[k + at];
        v = clip(x[e] + (u[at] <= 0.5 ? d1 : d2) * span, lo[j], hi[j]);
        ++at;
      }
      o[e] = clip(v, lo[j], hi[j]);
    }
  need(at == k, "pm_finish: fewer mutated entries than draws");
  return out;
}

// ---------------------------------------------------------------------------------- crowding distance
// crowding_terms(F (p, m), p >= 3) -> (p, m): for each point and objective, the normalised gaps to its
// neighbours in that objective's stable order (numpy's: NaN last), summed: (to_last + to_next), 0 where a
// term is NaN (a zero range); the caller sums over objectives and divides by m (numpy's reduction order).
Arr crowding_terms(const Arr & F)
{
  need(F.ndim() == 2 && F.shape(0) >= 3, "crowding_terms: F (p, m) with p >= 3");
  const py::ssize_t p = F.shape(0), m = F.shape(1);
  const double inf = std::numeric_limits<double>::infinity();
  const double * f = F.data();
  Arr S({p, m});
  double * s = S.mutable_data();
  std::vector<py::ssize_t> I(p);
  std::vector<double> fs(p), gap(p + 1);
  for (py::ssize_t j = 0; j < m; ++j)
  {
    std::iota(I.begin(), I.end(), py::ssize_t(0));
    auto col = [&](py::ssize_t r) { return f[r * m + j]; };
    std::stable_sort(I.begin(), I.end(), [&](py::ssize_t a, py::ssize_t b) {
      const double x = col(a), y = col(b);
      return x < y || (std::isnan(y) && !std::isnan(x));  // numpy's DOUBLE_LT: NaN sorts last
    });
    for (py::ssize_t t = 0; t < p; ++t)
      fs[t] = col(I[t]);
    double norm = fs[p - 1] - fs[0];
    if (norm == 0)
      norm = std::numeric_limits<double>::quiet_NaN();
    gap[0] = fs[0] + inf;
    gap[p] = inf - fs[p - 1];
    for (py::ssize_t t = 1; t < p; ++t)
      gap[t] = fs[t] - fs[t - 1];
    for (py::ssize_t t = 0; t < p; ++t)
    {
      double a = gap[t] / norm, b = gap[t + 1] / norm;
      if (std::isnan(a))
        a = 0.0;
      if (std::isnan(b))
        b = 0.0;
      s[I[t] * m + j] = a + b;
    }
  }
  return S;
}

// -------------------------------------------------------------------------------------- tournament
// tournament_picks(a, b (t), CV (p), F (p, m), crowding (p)) -> (S (t), tie (t)): pymoo's binary_tournament
// for every pair at once (the feasibility rule, then dominance, then the larger crowding), S the winner where
// the rules decide and a, tie where they do not (the caller draws those, in order).
py::tuple tournament_picks(
  const py::array_t<long, py::array::c_style | py::array::forcecast> & a,
  const py::array_t<long, py::array::c_style | py::array::forcecast> & b, const Arr & CV, const Arr & F,
  const Arr & crowding)
{
  const py::ssize_t t = a.size(), p = CV.size();
  need(b.size() == t && F.ndim() == 2 && F.shape(0) == p && crowding.size() == p, "tournament_picks: sizes");
  const py::ssize_t m = F.shape(1);
  const long *pa = a.data(), *pb = b.data();
  const double *cv = CV.data(), *f = F.data(), *cd = crowding.data();
  py::array_t<long> S(t);
  BArr tie(t);
  long * s = S.mutable_data();
  bool * ti = tie.mutable_data();
  for (py::ssize_t i = 0; i < t; ++i)
  {
    const long x = pa[i], y = pb[i];
    need(x >= 0 && x < p && y >= 0 && y < p, "tournament_picks: index out of range");
    const double cva = cv[x], cvb = cv[y];
    bool pick_a, pick_b;
    if (cva > 0.0 || cvb > 0.0)
    {
      pick_a = cva < cvb;
      pick_b = cva > cvb;
    }
    else
    {
      bool a_better = false, b_better = false;
      for (py::ssize_t j = 0; j < m; ++j)
      {
        const double fa = f[x * m + j], fb = f[y * m + j];
        a_better = a_better || fa < fb;
        b_better = b_better || fb < fa;
      }
      const bool dom_a = a_better && !b_better, dom_b = b_better && !a_better;
      const bool open = !dom_a && !dom_b;
      pick_a = dom_a || (open && cd[x] > cd[y]);
      pick_b = dom_b || (open && cd[x] < cd[y]);
    }
    s[i] = pick_a ? x : y;
    ti[i] = !pick_a && !pick_b;
  }
  return py::make_tuple(S, tie);
}

}  // namespace

PYBIND11_MODULE(_ga, m)
{
  m.doc() = "Element arithmetic of the planner's NSGA-II operators (planners/_ext/ga.cpp; planners/ga.py)";
  m.def("sbx_prepare", &sbx_prepare);
  m.def("sbx_bases", &sbx_bases);
  m.def("sbx_finish", &sbx_finish);
  m.def("pm_prepare", &pm_prepare);
  m.def("pm_bases", &pm_bases);
  m.def("pm_finish", &pm_finish);
  m.def("crowding_terms", &crowding_terms);
  m.def("tournament_picks", &tournament_picks);
}
