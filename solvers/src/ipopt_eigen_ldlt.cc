// librewam_ipopt_eigen_ldlt: Eigen's sparse LDL^T behind the Pardiso calling convention, so that Debian's Ipopt
// (3.11, built with MUMPS only, but with the linear-solver loader) can use it as `linear_solver pardiso`.
//
// Why it exists: Debian's sequential MUMPS 5.5 spends 1-4 ms per factorization and about 1 ms per solve on the
// refiner's KKT systems (about 1,700 rows, banded) whatever the ordering: a fixed per-front cost, measured with
// a standalone MUMPS driver (docs/solvers.md). Ipopt needs 1-3 factorizations per iteration, so MUMPS was about
// 95% of every Ipopt refinement. Eigen::SimplicialLDLT (AMD ordering) factors the same systems in tens of
// microseconds. No packaged library offers a faster sparse symmetric-indefinite factorization with inertia
// (SuiteSparse's CHOLMOD is Cholesky / LDL^T without pivoting too), and Ipopt 3.11's headers do not let a
// program plug in a linear solver class, so this shim implements the four entry points Ipopt's loader looks up.
//
// What it implements of Pardiso (exactly what IpPardisoSolverInterface uses, matrix type -2, real symmetric
// indefinite): phase 11 (analysis of the pattern), 22 (numerical factorization), 33 (solve, the solution
// overwrites B as IPARM(6) = 1 asks), -1 / 0 (release). The matrix comes as Pardiso's 1-based CSR upper
// triangle, which is the lower triangle in compressed columns. The factorization is LDL^T without pivoting (a
// symmetric fill-reducing permutation only), so the inertia is read from the signs of D (Sylvester), reported in
// IPARM(22) / IPARM(23) as Ipopt reads it. A zero pivot is reported as ERROR = -4 ("singular"), on which Ipopt
// raises its own regularization and factors again; every solve is refined against the matrix (see Solve).
// Not implemented (ERROR = -3 "invalid phase" / -1 "input inconsistent"): other matrix types, the iterative
// phases, several factorizations in one handle (MAXFCT > 1).
#include <Eigen/OrderingMethods>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <algorithm>
#include <cmath>
#include <cstring>
#include <iterator>
#include <limits>
#include <memory>
#include <new>
#include <vector>

namespace {

using SparseMatrix = Eigen::SparseMatrix<double, Eigen::ColMajor, int>;
// The matrix is handed to Eigen already in its fill-reducing order, as the upper triangle in compressed columns:
// the form SimplicialLDLT factors directly. Given the lower triangle with AMDOrdering, Eigen would permute and
// transpose it (permute_symm_to_symm) on every factorization, a third of the factorization's cost; the same
// ordering computed once here gives the same factors, bit for bit.
using Ldlt = Eigen::SimplicialLDLT<SparseMatrix, Eigen::Upper, Eigen::NaturalOrdering<int>>;
using Permutation = Eigen::PermutationMatrix<Eigen::Dynamic, Eigen::Dynamic, int>;

struct Handle {
  int n = 0;
  int nnz = 0;
  std::vector<int> ia, ja;       // the analysed pattern (to check later calls against)
  std::vector<int> slot;         // input entry -> value index in `matrix` (duplicates add up)
  std::vector<int> slot_ordered; // input entry -> value index in `ordered`
  // Whether no two input entries share a slot (Ipopt merges duplicates): then a factorization assigns the values
  // and zeroes only the entries no input reaches (the added diagonal), instead of clearing both arrays and adding.
  bool distinct_slots = false;
  std::vector<int> unreached, unreached_ordered;  // value indices in `matrix` / `ordered` no input entry reaches
  SparseMatrix matrix;           // lower triangle, compressed columns (for the residuals of the refinement)
  Permutation p, pinv;           // AMD: ordered = P A P^T
  SparseMatrix ordered;          // upper triangle of P A P^T, compressed columns (what is factored)
  Ldlt ldlt;
  bool factored = false;
};

// Pardiso's ERROR codes used here.
constexpr int kOk = 0;
constexpr int kInconsistent = -1;
constexpr int kNoMemory = -2;
constexpr int kReordering = -3;
constexpr int kZeroPivot = -4;

int Analyse(Handle* h, int n, const int* ia, const int* ja) {
  if (n < 1 || ia == nullptr || ja == nullptr || ia[0] != 1) return kInconsistent;
  const int nnz = ia[n] - 1;
  if (nnz < 0) return kInconsistent;
  h->n = n;
  h->nnz = nnz;
  h->ia.assign(ia, ia + n + 1);
  h->ja.assign(ja, ja + nnz);
  // Entry (row i, column j) of the upper triangle is entry (j, i) of the lower one: column i, row j. Any entry
  // below the diagonal is mirrored the same way, so either triangle is accepted.
  std::vector<Eigen::Triplet<double, int>> entries;
  entries.reserve(static_cast<size_t>(nnz) + static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) {
    if (ia[i + 1] < ia[i]) return kInconsistent;
    for (int p = ia[i] - 1; p < ia[i + 1] - 1; ++p) {
      const int j = ja[p] - 1;
      if (j < 0 || j >= n) return kInconsistent;
      entries.emplace_back(std::max(i, j), std::min(i, j), 0.0);
    }
  }
  for (int i = 0; i < n; ++i) entries.emplace_back(i, i, 0.0);  // every diagonal entry present
  h->matrix.resize(n, n);
  h->matrix.setFromTriplets(entries.begin(), entries.end());
  h->matrix.makeCompressed();
  // Where each input entry lands: binary search in its column.
  h->slot.resize(static_cast<size_t>(nnz));
  const int* outer = h->matrix.outerIndexPtr();
  const int* inner = h->matrix.innerIndexPtr();
  for (int i = 0; i < n; ++i) {
    for (int p = ia[i] - 1; p < ia[i + 1] - 1; ++p) {
      const int j = ja[p] - 1;
      const int col = std::min(i, j), row = std::max(i, j);
      const int* begin = inner + outer[col];
      const int* end = inner + outer[col + 1];
      const int* at = std::lower_bound(begin, end, row);
      if (at == end || *at != row) return kInconsistent;
      h->slot[static_cast<size_t>(p)] = static_cast<int>(at - inner);
    }
  }
  // The ordering Eigen's AMDOrdering gives the full symmetric matrix (what SimplicialLDLT<Lower, AMD> does).
  {
    SparseMatrix full;
    full = h->matrix.selfadjointView<Eigen::Lower>();
    Eigen::AMDOrdering<int> amd;
    amd(full, h->pinv);
    if (h->pinv.size() != n) return kReordering;
    h->p = h->pinv.inverse();
  }
  // The upper triangle of P A P^T, made by the very copy SimplicialLDLT<Lower, AMD> makes before every
  // factorization (the order of the entries within a column changes the factors' rounding), with every value the
  // index of its entry in `matrix`: where each value of `matrix` lands.
  double* values = h->matrix.valuePtr();
  for (int q = 0; q < h->matrix.nonZeros(); ++q) values[q] = static_cast<double>(q);
  h->ordered.resize(n, n);
  h->ordered.selfadjointView<Eigen::Upper>() = h->matrix.selfadjointView<Eigen::Lower>().twistedBy(h->p);
  std::vector<int> moved(static_cast<size_t>(h->matrix.nonZeros()), -1);  // value index in `matrix` -> `ordered`
  for (int q = 0; q < h->ordered.nonZeros(); ++q) {
    const double source = h->ordered.valuePtr()[q];
    if (!(source >= 0.0 && source < static_cast<double>(moved.size()))) return kInconsistent;
    moved[static_cast<size_t>(source)] = q;
  }
  if (std::find(moved.begin(), moved.end(), -1) != moved.end()) return kInconsistent;
  h->slot_ordered.resize(h->slot.size());
  for (size_t e = 0; e < h->slot.size(); ++e) h->slot_ordered[e] = moved[static_cast<size_t>(h->slot[e])];
  std::vector<int> hits(static_cast<size_t>(h->matrix.nonZeros()), 0);
  for (const int q : h->slot) ++hits[static_cast<size_t>(q)];
  h->distinct_slots = std::all_of(hits.begin(), hits.end(), [](int c) { return c <= 1; });
  h->unreached.clear();
  h->unreached_ordered.clear();
  for (size_t q = 0; q < hits.size(); ++q) {
    if (hits[q] == 0) {
      h->unreached.push_back(static_cast<int>(q));
      h->unreached_ordered.push_back(moved[q]);
    }
  }
  h->ldlt.analyzePattern(h->ordered);
  if (h->ldlt.info() != Eigen::Success) return kReordering;
  h->factored = false;
  return kOk;
}

bool SamePattern(const Handle& h, int n, const int* ia, const int* ja) {
  return n == h.n && ia != nullptr && ja != nullptr && ia[n] - 1 == h.nnz &&
         std::equal(h.ia.begin(), h.ia.end(), ia) && std::equal(h.ja.begin(), h.ja.end(), ja);
}

// Iterative refinement: without pivoting a small pivot costs accuracy, which a few residual corrections recover
// (Ipopt refines its full primal-dual steps too, but not every system it solves: without this the least-squares
// multipliers at Ipopt's start came out wrong, dual infeasibility 110 instead of 4.2 on the bicycle example).
// A solve is refined while its residual exceeds kRefineAbove (1 + |b|_inf), Ipopt's own bar for its steps
// (residual_ratio_max): refining down to 1e-15 took 1.7 extra back-solves and residuals per call on average,
// 4% of an Ipopt refinement set's instructions, and changed no feasibility or PDMS figure
// (docs/solvers.md).
constexpr int kMaxRefinementSteps = 10;
constexpr double kRefineAbove = 1e-10;

// x = A^{-1} b from the factors of P A P^T.
template <typename Rhs>
Eigen::MatrixXd SolveOnce(const Handle& h, const Rhs& b) {
  Eigen::MatrixXd y = h.p * b;
  h.ldlt.matrixL().solveInPlace(y);
  y = h.ldlt.vectorD().asDiagonal().inverse() * y;
  h.ldlt.matrixU().solveInPlace(y);
  return h.pinv * y;
}

// x = A^{-1} b for the columns of b, refined; returns the worst relative residual |b - A x|_inf / (1 + |b|_inf).
double SolveRefined(const Handle& h, const Eigen::Ref<const Eigen::MatrixXd>& b, Eigen::MatrixXd* x,
                    int* steps) {
  *x = SolveOnce(h, b);
  const auto a = h.matrix.selfadjointView<Eigen::Lower>();
  double worst = 0.0;
  for (int c = 0; c < b.cols(); ++c) {
    const double scale = 1.0 + b.col(c).lpNorm<Eigen::Infinity>();
    Eigen::VectorXd r = b.col(c) - a * x->col(c);
    double norm = r.lpNorm<Eigen::Infinity>();
    for (int k = 0; k < kMaxRefinementSteps && norm > kRefineAbove * scale; ++k) {
      const Eigen::VectorXd candidate = x->col(c) + SolveOnce(h, r);
      Eigen::VectorXd r_new = b.col(c) - a * candidate;
      const double norm_new = r_new.lpNorm<Eigen::Infinity>();
      if (!(norm_new < 0.5 * norm)) break;  // no longer improving
      x->col(c) = candidate;
      r = std::move(r_new);
      norm = norm_new;
      ++*steps;
    }
    worst = std::max(worst, std::isfinite(norm) ? norm / scale : std::numeric_limits<double>::infinity());
  }
  return worst;
}

// Factors `h->matrix`. A zero (or NaN) pivot is ERROR = -4, "singular": the KKT matrix's (2,2) block is 0
// until Ipopt regularizes it, and a constraint row eliminated before its neighbours then meets a zero pivot;
// Ipopt answers with its own regularization (delta_c, delta_w) and keeps it in later iterations. (Shifting the
// diagonal here instead and refining the solves was tried: it needs two factorizations per iteration and made
// refinements 1.3-2x slower, docs/solvers.md.)
int Factor(Handle* h, const double* a, int* iparm) {
  double* values = h->matrix.valuePtr();
  double* ordered = h->ordered.valuePtr();
  if (h->distinct_slots) {
    for (const int q : h->unreached) values[q] = 0.0;
    for (const int q : h->unreached_ordered) ordered[q] = 0.0;
    for (int p = 0; p < h->nnz; ++p) {
      const double v = 0.0 + a[p];  // what adding to a cleared entry gives, bit for bit (-0.0 becomes +0.0)
      values[h->slot[static_cast<size_t>(p)]] = v;
      ordered[h->slot_ordered[static_cast<size_t>(p)]] = v;
    }
  } else {
    std::fill(values, values + h->matrix.nonZeros(), 0.0);
    std::fill(ordered, ordered + h->ordered.nonZeros(), 0.0);
    for (int p = 0; p < h->nnz; ++p) {
      values[h->slot[static_cast<size_t>(p)]] += a[p];
      ordered[h->slot_ordered[static_cast<size_t>(p)]] += a[p];
    }
  }
  h->factored = false;
  h->ldlt.factorize(h->ordered);
  if (h->ldlt.info() != Eigen::Success) return kZeroPivot;
  const Eigen::VectorXd& d = h->ldlt.vectorD();
  int positive = 0, negative = 0;
  for (int i = 0; i < d.size(); ++i) {
    if (!(d[i] != 0.0) || !std::isfinite(d[i])) return kZeroPivot;
    (d[i] > 0.0 ? positive : negative) += 1;
  }
  iparm[13] = 0;  // perturbed pivots: none (this solver never perturbs)
  iparm[21] = positive;
  iparm[22] = negative;
  h->factored = true;
  return kOk;
}

int Solve(Handle* h, int nrhs, double* b, double* x, int* iparm) {
  if (!h->factored || nrhs < 1 || b == nullptr) return kInconsistent;
  Eigen::Map<Eigen::MatrixXd> rhs(b, h->n, nrhs);
  Eigen::MatrixXd solution;
  int steps = 0;
  (void)SolveRefined(*h, rhs, &solution, &steps);  // Ipopt judges the residual of its own systems
  if (!solution.allFinite()) return kZeroPivot;
  iparm[6] = steps;
  if (iparm[5] != 0 || x == nullptr) {
    rhs = solution;  // IPARM(6) = 1: the solution overwrites B (what Ipopt asks and reads)
  }
  if (x != nullptr) Eigen::Map<Eigen::MatrixXd>(x, h->n, nrhs) = solution;
  return kOk;
}

// The last handles this thread released, kept for their analysed patterns: the refiner solves many problems of a
// few structures in turn (a set's agents with and without the map, pedestrians, the modes' egos with their
// clearance rows), one analysis per Ipopt solve. The analysis (the fill-reducing ordering and the
// elimination tree) is about 6 M instructions, 1 ms of a 7 ms refinement. An analysis of a kept pattern takes its
// handle back; the ordering is deterministic, so results do not depend on it. At most kSpares are kept, the most
// recently released last. (A DSO's thread-local destructors keep them loaded until they have run.)
constexpr std::size_t kSpares = 4;
thread_local std::vector<std::unique_ptr<Handle>> spares;
// Set when this thread's `spares` have been destroyed (thread exit): an Ipopt application that outlives it (one
// kept in another thread_local, destroyed later) then releases its handle by deleting it. A bool has no destructor,
// so it stays readable to the end of the thread.
thread_local bool spare_destroyed = false;
struct SpareGuard {
  ~SpareGuard() { spare_destroyed = true; }
};

}  // namespace

extern "C" {

// The loader takes the presence of this symbol to mean "Pardiso >= 4.0 calling convention" (with DPARM).
__attribute__((visibility("default"))) void pardiso_ipopt_newinterface() {}

__attribute__((visibility("default"))) void pardisoinit(void* pt, const int* mtype, const int* /*solver*/,
                                                        int* iparm, double* dparm, int* error) {
  std::memset(pt, 0, 64 * sizeof(void*));
  if (iparm != nullptr) std::fill(iparm, iparm + 64, 0);
  if (dparm != nullptr) std::fill(dparm, dparm + 64, 0.0);
  if (error != nullptr) *error = (mtype != nullptr && *mtype == -2) ? kOk : kInconsistent;
}

__attribute__((visibility("default"))) void pardiso(void** pt, const int* maxfct, const int* /*mnum*/,
                                                    const int* mtype, const int* phase, const int* n,
                                                    const double* a, const int* ia, const int* ja,
                                                    const int* /*perm*/, const int* nrhs, int* iparm,
                                                    const int* /*msglvl*/, double* b, double* x, int* error,
                                                    double* /*dparm*/) {
  if (error == nullptr) return;
  if (pt == nullptr || phase == nullptr || n == nullptr || mtype == nullptr || iparm == nullptr) {
    *error = kInconsistent;
    return;
  }
  int status = kOk;
  try {
    auto* h = static_cast<Handle*>(pt[0]);
    const int ph = *phase;
    if (ph <= 0) {  // -1: release everything; 0: release the factors
      if (h != nullptr) {
        h->factored = false;
        if (spare_destroyed) {
          delete h;
        } else {
          thread_local SpareGuard guard;  // constructed after `spares`' first use, so destroyed before it
          (void)guard;
          spares.emplace_back(h);
          if (spares.size() > kSpares) spares.erase(spares.begin());
        }
      }
      pt[0] = nullptr;
      *error = kOk;
      return;
    }
    if (*mtype != -2 || (maxfct != nullptr && *maxfct != 1)) {
      *error = kInconsistent;
      return;
    }
    const int first = ph / 10, last = ph % 10;  // 11, 12, 13, 22, 23, 33
    if (first < 1 || first > 3 || last < first || last > 3) {
      *error = kReordering;
      return;
    }
    if (first == 1) {
      bool analysed = false;
      if (h == nullptr) {
        for (auto it = spares.rbegin(); it != spares.rend(); ++it) {
          if (SamePattern(**it, *n, ia, ja)) {
            h = it->release();  // analysed already
            spares.erase(std::next(it).base());
            pt[0] = h;
            analysed = true;
            break;
          }
        }
      }
      if (!analysed) {
        if (h == nullptr) {
          h = new Handle();
          pt[0] = h;
        }
        status = Analyse(h, *n, ia, ja);
      }
    } else if (h == nullptr || !SamePattern(*h, *n, ia, ja)) {
      status = kInconsistent;
    }
    if (status == kOk && first <= 2 && last >= 2) status = Factor(h, a, iparm);
    if (status == kOk && last == 3) status = Solve(h, nrhs != nullptr ? *nrhs : 0, b, x, iparm);
  } catch (const std::bad_alloc&) {
    status = kNoMemory;
  } catch (...) {
    status = kInconsistent;
  }
  *error = status;
}

}  // extern "C"
