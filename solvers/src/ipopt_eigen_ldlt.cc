// librewam_ipopt_eigen_ldlt: Eigen's sparse LDL^T behind HSL MA27's calling convention, so that Debian's Ipopt
// (3.11, built with MUMPS only, but with the linear-solver loader) can use it as its MA27: ipopt_solver.cc loads
// this module by its full path and hands its four entry points (rewam_ma27ad / bd / cd / id) to Ipopt's HSL
// loader with LSL_setMA27. It carries no other library's name (no SONAME of Pardiso's or HSL's, no exported
// symbol of theirs), so no program that asks for those libraries can be given it.
//
// Why it exists: Debian's sequential MUMPS is slow on the refiner's small banded KKT systems (a fixed cost per
// front), and no packaged library offers a faster sparse symmetric-indefinite factorization with inertia;
// Ipopt 3.11's headers do not let a program plug in a linear solver class. docs/solvers.md has the figures.
//
// The factorization is LDL^T without pivoting (a symmetric fill-reducing AMD permutation only). That is sound
// for quasi-definite matrices [H + Sigma + delta_w I, J^T; J, -delta_c I] with the (1,1) block positive definite
// and delta_c > 0: every symmetric permutation of such a matrix has an LDL^T factorization (Vanderbei 1995), and
// the inertia is read from the signs of D (Sylvester). ipopt_solver.cc makes Ipopt perturb every system's (2,2)
// block (perturb_always_cd) for that reason. On any other matrix a pivot may vanish by cancellation; a pivot
// tiny relative to the entries that formed it (kTinyPivot, Factor) is therefore reported as zero, "rank
// deficient", on which Ipopt raises its regularization delta_w and factors again, until the (1,1) block is
// positive definite and the matrix quasi-definite. Every solve is refined against the matrix (SolveRefined).
//
// MA27 keeps its factors in the caller's arrays and has no release call, so here:
//   MA27AD analyses the pattern (or takes back this thread's analysis of the same pattern) and writes the
//          analysis' id into IKEEP; it asks for LA = NZ (A keeps the input values, never overwritten) and LIW =
//          8 + 2 NZ (a header and a copy of the pattern);
//   MA27BD finds the analysis by IKEEP's id (analysing IRN / ICN again if this thread no longer has it),
//          factors A's values, writes the header (id, factorization ticket) and, once per analysis, the pattern
//          into IW; INFO(15) is the number of negative pivots, IFLAG 3 a zero pivot ("rank deficient",
//          which Ipopt treats as singular);
//   MA27CD solves with the factors of IW's ticket, refined; when this thread no longer has them (another
//          thread, or evicted) it factors A's values again from IW's pattern first.
// Analyses and factors are kept per thread, the last kMa27Kept; ids and tickets are unique in the process.
#include <Eigen/OrderingMethods>
#include <Eigen/SparseCholesky>
#include <Eigen/SparseCore>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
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
  // The analysed pattern as given (MA27's 1-based triplets: ia rows, ja columns), to find it again.
  std::vector<int> ia, ja;
  std::vector<int> slot;         // input entry -> value index in `matrix` (duplicates add up)
  std::vector<int> slot_ordered; // input entry -> value index in `ordered`
  // Whether an input entry is the first to reach its slot: a factorization assigns it (and adds the later ones),
  // and zeroes only the entries no input reaches (the added diagonal), instead of clearing both arrays first.
  std::vector<char> first;
  std::vector<int> unreached, unreached_ordered;  // value indices in `matrix` / `ordered` no input entry reaches
  SparseMatrix matrix;           // lower triangle, compressed columns (for the residuals of the refinement)
  Permutation p, pinv;           // AMD: ordered = P A P^T
  SparseMatrix ordered;          // upper triangle of P A P^T, compressed columns (what is factored)
  Ldlt ldlt;
  std::vector<double> pivot_scale;  // Factor: what each pivot is made of (kTinyPivot)
  bool factored = false;
  std::uint64_t id = 0;      // MA27: the analysis, as written into IKEEP and IW
  std::uint64_t ticket = 0;  // MA27: the factorization now held, as written into IW
};

// The analysis' and factorization's own status codes (MA27's are made from them).
constexpr int kOk = 0;
constexpr int kInconsistent = -1;
constexpr int kNoMemory = -2;
constexpr int kReordering = -3;
constexpr int kZeroPivot = -4;

// The analysis of the entries (row[p], col[p]), 0-based and in range, of a symmetric n x n matrix; either
// triangle (an entry below the diagonal is mirrored), duplicates add up.
int AnalyseEntries(Handle* h, int n, const std::vector<int>& row, const std::vector<int>& col) {
  const int nnz = static_cast<int>(row.size());
  h->n = n;
  h->nnz = nnz;
  std::vector<Eigen::Triplet<double, int>> entries;
  entries.reserve(static_cast<size_t>(nnz) + static_cast<size_t>(n));
  for (int p = 0; p < nnz; ++p) {
    const int i = row[static_cast<size_t>(p)], j = col[static_cast<size_t>(p)];
    entries.emplace_back(std::max(i, j), std::min(i, j), 0.0);
  }
  for (int i = 0; i < n; ++i) entries.emplace_back(i, i, 0.0);  // every diagonal entry present
  h->matrix.resize(n, n);
  h->matrix.setFromTriplets(entries.begin(), entries.end());
  h->matrix.makeCompressed();
  // Where each input entry lands: binary search in its column.
  h->slot.resize(static_cast<size_t>(nnz));
  const int* outer = h->matrix.outerIndexPtr();
  const int* inner = h->matrix.innerIndexPtr();
  for (int p = 0; p < nnz; ++p) {
    const int i = row[static_cast<size_t>(p)], j = col[static_cast<size_t>(p)];
    const int c = std::min(i, j), r = std::max(i, j);
    const int* begin = inner + outer[c];
    const int* end = inner + outer[c + 1];
    const int* at = std::lower_bound(begin, end, r);
    if (at == end || *at != r) return kInconsistent;
    h->slot[static_cast<size_t>(p)] = static_cast<int>(at - inner);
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
  h->first.resize(h->slot.size());
  for (size_t e = 0; e < h->slot.size(); ++e) h->first[e] = hits[static_cast<size_t>(h->slot[e])]++ == 0 ? 1 : 0;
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

// A pivot of A = L D L^T is d_i = a_ii - sum_{k<i} L_ik^2 d_k (in the permuted order). It counts as zero when
// cancellation left less than kTinyPivot of the magnitude of the terms it is made of:
//   |d_i| <= kTinyPivot (|a_ii| + sum_{k<i} L_ik^2 |d_k|),
// a norm of the part of A that formed the pivot. Its sign is then no longer trustworthy, nor the inertia read
// from it. In a quasi-definite matrix no pivot cancels (the (1,1) pivots add positive terms, the (2,2) pivots
// negative ones, beyond the Cholesky-like updates within each block), so the rule fires only on matrices this
// factorization is not meant for, or on ill-conditioned blocks (condition above about 1 / kTinyPivot). The norm
// of the whole matrix would be the wrong scale: an interior-point KKT matrix holds barrier terms up to about
// 1 / mu next to legitimate pivots of about delta_c (1e-8 mu^(1/4)), which a global bar would call zero.
constexpr double kTinyPivot = 1e-12;

// Factors `h->matrix`. A zero, tiny (above) or NaN pivot is kZeroPivot, "singular": Ipopt then raises its
// regularization (delta_w, with perturb_always_cd delta_c > 0 is always there) and factors again, and keeps it in
// later iterations. (Shifting the diagonal here instead and refining the solves was tried: it needs two
// factorizations per iteration and made refinements 1.3-2x slower, docs/solvers.md.)
int Factor(Handle* h, const double* a, int* negative_pivots) {
  double* values = h->matrix.valuePtr();
  double* ordered = h->ordered.valuePtr();
  for (const int q : h->unreached) values[q] = 0.0;
  for (const int q : h->unreached_ordered) ordered[q] = 0.0;
  for (int p = 0; p < h->nnz; ++p) {
    const size_t e = static_cast<size_t>(p);
    if (h->first[e] != 0) {
      const double v = 0.0 + a[p];  // what adding to a cleared entry gives, bit for bit (-0.0 becomes +0.0)
      values[h->slot[e]] = v;
      ordered[h->slot_ordered[e]] = v;
    } else {
      values[h->slot[e]] += a[p];
      ordered[h->slot_ordered[e]] += a[p];
    }
  }
  h->factored = false;
  h->ldlt.factorize(h->ordered);
  if (h->ldlt.info() != Eigen::Success) return kZeroPivot;
  const Eigen::VectorXd& d = h->ldlt.vectorD();
  for (int i = 0; i < d.size(); ++i) {
    if (!(d[i] != 0.0) || !std::isfinite(d[i])) return kZeroPivot;
  }
  // The magnitudes the pivots are made of: |a_ii| (the diagonal of `ordered`, the last entry of its upper-
  // triangle column), plus L_ik^2 |d_k| over the strictly lower entries of L's column k.
  const int n = h->n;
  h->pivot_scale.resize(static_cast<size_t>(n));
  const int* outer = h->ordered.outerIndexPtr();
  const int* inner = h->ordered.innerIndexPtr();
  for (int j = 0; j < n; ++j) {
    const int last = outer[j + 1] - 1;
    h->pivot_scale[static_cast<size_t>(j)] = last >= outer[j] && inner[last] == j ? std::abs(ordered[last]) : 0.0;
  }
  const auto& l = h->ldlt.matrixL().nestedExpression();
  for (int k = 0; k < n; ++k) {
    const double dk = std::abs(d[k]);
    for (Eigen::SparseMatrix<double, Eigen::ColMajor, int>::InnerIterator it(l, k); it; ++it) {
      if (it.row() > k) h->pivot_scale[static_cast<size_t>(it.row())] += it.value() * it.value() * dk;
    }
  }
  int negative = 0;
  for (int i = 0; i < n; ++i) {
    if (std::abs(d[i]) <= kTinyPivot * h->pivot_scale[static_cast<size_t>(i)]) return kZeroPivot;
    if (d[i] < 0.0) ++negative;
  }
  *negative_pivots = negative;
  h->factored = true;
  return kOk;
}

// --- MA27 ---------------------------------------------------------------------------------------------------

// This thread's MA27 analyses (with their last factorization), the most recently used last.
constexpr std::size_t kMa27Kept = 4;
thread_local std::vector<std::unique_ptr<Handle>> ma27_kept;
std::atomic<std::uint64_t> ma27_counter{0};  // ids and tickets, unique in the process
constexpr int kMa27Magic = 0x52574c54;       // "RWLT": IKEEP and IW were written here
constexpr int kMa27Header = 8;               // IW: magic, id (2), ticket (2), N, NZ, 0; then IRN, ICN

// MA27's INFO(1) values used here.
constexpr int kMa27Ok = 0;
constexpr int kMa27BadN = -1;
constexpr int kMa27BadNz = -2;
constexpr int kMa27SmallLiw = -3;
constexpr int kMa27SmallLa = -4;
constexpr int kMa27OutOfRange = 1;  // MA27 warns and ignores such entries; Ipopt stops on it
constexpr int kMa27RankDeficient = 3;

void PutId(int* at, std::uint64_t v) {
  at[0] = static_cast<int>(static_cast<std::uint32_t>(v & 0xffffffffu));
  at[1] = static_cast<int>(static_cast<std::uint32_t>(v >> 32));
}
std::uint64_t GetId(const int* at) {
  return static_cast<std::uint64_t>(static_cast<std::uint32_t>(at[0])) |
         (static_cast<std::uint64_t>(static_cast<std::uint32_t>(at[1])) << 32);
}

Handle* Ma27Find(std::uint64_t id) {
  for (auto it = ma27_kept.rbegin(); it != ma27_kept.rend(); ++it) {
    if ((*it)->id == id) {
      if (it != ma27_kept.rbegin()) {  // most recently used last
        std::unique_ptr<Handle> h = std::move(*it);
        ma27_kept.erase(std::next(it).base());
        ma27_kept.push_back(std::move(h));
      }
      return ma27_kept.back().get();
    }
  }
  return nullptr;
}

bool Ma27InRange(int n, int nz, const int* irn, const int* icn) {
  for (int p = 0; p < nz; ++p) {
    if (irn[p] < 1 || irn[p] > n || icn[p] < 1 || icn[p] > n) return false;
  }
  return true;
}

// A new analysis of the 1-based triplets, kept as this thread's most recent under `id` (0: a new one); returns
// INFO(1).
int Ma27Analyse(int n, int nz, const int* irn, const int* icn, std::uint64_t id, Handle** out) {
  *out = nullptr;
  if (!Ma27InRange(n, nz, irn, icn)) return kMa27OutOfRange;
  auto h = std::make_unique<Handle>();
  std::vector<int> row(static_cast<size_t>(nz)), col(static_cast<size_t>(nz));
  for (int p = 0; p < nz; ++p) {
    row[static_cast<size_t>(p)] = irn[p] - 1;
    col[static_cast<size_t>(p)] = icn[p] - 1;
  }
  const int status = AnalyseEntries(h.get(), n, row, col);
  if (status != kOk) return status == kNoMemory ? kMa27SmallLa : kMa27BadNz;
  h->ia.assign(irn, irn + nz);
  h->ja.assign(icn, icn + nz);
  h->id = id != 0 ? id : ++ma27_counter;
  ma27_kept.push_back(std::move(h));
  if (ma27_kept.size() > kMa27Kept) ma27_kept.erase(ma27_kept.begin());
  *out = ma27_kept.back().get();
  return kMa27Ok;
}

// IKEEP names the analysis (what MA27BD looks it up by).
void Ma27Name(const Handle* h, int* ikeep) {
  ikeep[0] = kMa27Magic;
  PutId(ikeep + 1, h->id);
}

// A new analysis of the triplets, named in IKEEP; returns INFO(1).
int Ma27AnalyseInto(int n, int nz, const int* irn, const int* icn, int* ikeep, Handle** h) {
  const int status = Ma27Analyse(n, nz, irn, icn, 0, h);
  if (status == kMa27Ok) Ma27Name(*h, ikeep);
  return status;
}

// The frame of MA27AD and MA27BD: INFO cleared, N and NZ checked, then `body` (which returns INFO(1));
// exceptions become MA27's codes (no memory: "LA too small", with NZ as the size).
template <typename Body>
int Ma27Frame(int* info, const int* n, const int* nz, const Body& body) {
  std::fill(info, info + 20, 0);
  int status = kMa27Ok;
  try {
    status = (n == nullptr || *n < 1) ? kMa27BadN : (nz == nullptr || *nz < 0) ? kMa27BadNz : body();
  } catch (const std::bad_alloc&) {
    status = kMa27SmallLa;
    info[1] = nz != nullptr ? std::max(*nz, 1) : 1;
  } catch (...) {
    status = kMa27BadNz;
  }
  info[0] = status;
  return status;
}

}  // namespace

extern "C" {

// MA27ID: default controls (none of them is read here).
__attribute__((visibility("default"))) void rewam_ma27id(int* icntl, double* cntl) {
  if (icntl != nullptr) std::fill(icntl, icntl + 30, 0);
  if (cntl != nullptr) std::fill(cntl, cntl + 5, 0.0);
}

// MA27AD: analysis. INFO(5) / INFO(6) are the A and IW lengths MA27BD needs; NSTEPS and (in MA27BD) MAXFRT are 1,
// the work arrays Ipopt allocates for MA27CD from them being unused here.
__attribute__((visibility("default"))) void rewam_ma27ad(int* n, int* nz, const int* irn, const int* icn,
                                                        int* /*iw*/, int* /*liw*/, int* ikeep, int* /*iw1*/,
                                                        int* nsteps, int* iflag, int* /*icntl*/, double* /*cntl*/,
                                                        int* info, double* ops) {
  if (info == nullptr) return;
  const int status = Ma27Frame(info, n, nz, [&]() -> int {
    if ((*nz > 0 && (irn == nullptr || icn == nullptr)) || ikeep == nullptr) return kMa27BadNz;
    std::uint64_t kept = 0;  // an analysis of the same pattern this thread has
    for (auto it = ma27_kept.rbegin(); it != ma27_kept.rend() && kept == 0; ++it) {
      const Handle& k = **it;
      if (k.n == *n && k.nnz == *nz && std::equal(k.ia.begin(), k.ia.end(), irn) &&
          std::equal(k.ja.begin(), k.ja.end(), icn)) {
        kept = k.id;
      }
    }
    Handle* h = kept != 0 ? Ma27Find(kept) : nullptr;
    if (h != nullptr) {
      Ma27Name(h, ikeep);
    } else {
      const int analysed = Ma27AnalyseInto(*n, *nz, irn, icn, ikeep, &h);
      if (analysed != kMa27Ok) return analysed;
    }
    info[4] = std::max(*nz, 1);       // NRLNEC: A holds the input values only
    info[5] = kMa27Header + 2 * *nz;  // NIRNEC: the header and the pattern
    if (nsteps != nullptr) *nsteps = 1;
    if (ops != nullptr) *ops = 0.0;
    return kMa27Ok;
  });
  if (iflag != nullptr) *iflag = status;
}

// MA27BD: factorization of A's first NZ values (duplicates add up), A itself untouched.
__attribute__((visibility("default"))) void rewam_ma27bd(int* n, int* nz, const int* irn, const int* icn,
                                                        double* a, int* la, int* iw, int* liw, int* ikeep,
                                                        int* /*nsteps*/, int* maxfrt, int* /*iw1*/,
                                                        int* /*icntl*/, double* /*cntl*/, int* info) {
  if (info == nullptr) return;
  if (maxfrt != nullptr) *maxfrt = 1;
  (void)Ma27Frame(info, n, nz, [&]() -> int {
    if ((*nz > 0 && (irn == nullptr || icn == nullptr || a == nullptr)) || ikeep == nullptr || iw == nullptr ||
        la == nullptr || liw == nullptr) {
      return kMa27BadNz;
    }
    if (*la < std::max(*nz, 1)) {
      info[1] = std::max(*nz, 1);
      return kMa27SmallLa;
    }
    if (*liw < kMa27Header + 2 * *nz) {
      info[1] = kMa27Header + 2 * *nz;
      return kMa27SmallLiw;
    }
    Handle* h = ikeep[0] == kMa27Magic ? Ma27Find(GetId(ikeep + 1)) : nullptr;
    if (h != nullptr && (h->n != *n || h->nnz != *nz)) h = nullptr;  // IKEEP of another pattern: analyse again
    if (h == nullptr) {
      const int analysed = Ma27AnalyseInto(*n, *nz, irn, icn, ikeep, &h);
      if (analysed != kMa27Ok) return analysed;
    }
    // The header, and once per analysis the pattern (IW keeps it from one factorization to the next).
    if (!(iw[0] == kMa27Magic && GetId(iw + 1) == h->id && iw[5] == *n && iw[6] == *nz)) {
      std::copy(irn, irn + *nz, iw + kMa27Header);
      std::copy(icn, icn + *nz, iw + kMa27Header + *nz);
      iw[0] = kMa27Magic;
      PutId(iw + 1, h->id);
      iw[5] = *n;
      iw[6] = *nz;
      iw[7] = 0;
    }
    PutId(iw + 3, 0);
    int negative = 0;
    if (Factor(h, a, &negative) != kOk) {
      info[1] = *n - 1;
      return kMa27RankDeficient;
    }
    h->ticket = ++ma27_counter;
    PutId(iw + 3, h->ticket);
    info[14] = negative;
    return kMa27Ok;
  });
}

// MA27CD: RHS = A^{-1} RHS with the factors of MA27BD. MA27CD has no error return: when the factorization cannot
// be had (IW not written by MA27BD, a failed factorization) the RHS becomes NaN, which Ipopt's own residual check
// rejects.
__attribute__((visibility("default"))) void rewam_ma27cd(int* n, double* a, int* la, int* iw, int* liw,
                                                        double* /*w*/, int* /*maxfrt*/, double* rhs, int* /*iw1*/,
                                                        int* /*nsteps*/, int* /*icntl*/, double* /*cntl*/) {
  if (n == nullptr || *n < 1 || rhs == nullptr) return;
  Eigen::Map<Eigen::VectorXd> b(rhs, *n);
  // The factors IW names: this thread's, or made again from IW's pattern and A's values when this thread no
  // longer has them (another thread, or evicted; deterministic: the same factors as MA27BD made). Null when IW
  // was not written by a successful MA27BD.
  const auto factors = [&]() -> const Handle* {
    if (iw == nullptr || liw == nullptr || *liw < kMa27Header || iw[0] != kMa27Magic || iw[5] != *n ||
        iw[6] < 0 || *liw < kMa27Header + 2 * iw[6] || a == nullptr || la == nullptr || *la < iw[6]) {
      return nullptr;
    }
    const std::uint64_t id = GetId(iw + 1), ticket = GetId(iw + 3);
    if (ticket == 0) return nullptr;  // the last factorization failed
    Handle* h = Ma27Find(id);
    if (h != nullptr && h->factored && h->ticket == ticket) return h;
    const int nz = iw[6];
    const int* irn = iw + kMa27Header;
    const int* icn = iw + kMa27Header + nz;
    // The same analysis under the same id (IKEEP and IW keep naming it).
    if (h == nullptr && Ma27Analyse(*n, nz, irn, icn, id, &h) != kMa27Ok) return nullptr;
    int negative = 0;
    if (Factor(h, a, &negative) != kOk) return nullptr;
    h->ticket = ticket;
    return h;
  };
  try {
    const Handle* h = factors();
    if (h == nullptr) {
      b.setConstant(std::numeric_limits<double>::quiet_NaN());
      return;
    }
    Eigen::MatrixXd solution;
    int steps = 0;
    (void)SolveRefined(*h, b, &solution, &steps);
    b = solution.col(0);
  } catch (...) {
    b.setConstant(std::numeric_limits<double>::quiet_NaN());
  }
}

}  // extern "C"
