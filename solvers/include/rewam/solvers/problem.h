// rewam/solvers/problem.h: a backend-neutral nonlinear program with automatic differentiation.
//
// The problem, written once and handed to any backend (solver.h):
//
//   minimise_x   f(x) = sum_r 1/2 ||r_r(x_{S_r})||^2  +  sum_g g_g(x_{S_g})
//   subject to   lo_c <= c_c(x_{S_c}) <= up_c        for every constraint block c (equality when lo == up)
//                lo_x <= x <= up_x                  (variable bounds, +-infinity allowed)
//
// x is the concatenation of named variable blocks. Every term (residual block r, general scalar cost g,
// constraint block c) is a templated functor evaluated on an ordered list S of N distinct variables (its
// inputs) and returning M outputs; S is fixed when the term is added, so every sparsity pattern is fixed at
// set-up:
//   - constraint Jacobian dc/dx: one dense M x N block per constraint term, at its rows and the columns S;
//   - Hessian of the Lagrangian  sigma * f + sum_i lambda_i c_i: one dense N x N block per term, stored as
//     the merged lower triangle (row >= column) of the whole matrix; for a residual term the exact block is
//     J^T J + sum_k r_k Hess(r_k).
// A trajectory NLP (states and controls per step, dynamics between neighbours) therefore gets a banded
// pattern.
//
// A functor has the form (T is double or a forward-mode dual number; return false when x is outside its
// domain):
//   struct Dynamics { template <typename T> bool operator()(const T* x, T* out) const; };
// Derivatives come from Eigen's forward-mode AutoDiffScalar with a fixed derivative size N (first order) and
// the same type nested in itself (second order, exact Hessians; only for N <= kMaxSecondOrderInputs, above
// which a term has first derivatives only and Ipopt must use a limited-memory Hessian). Use ADL-friendly
// maths in functors (`using std::sin; sin(x)`), no std:: qualification on calls taking T. A linear constraint
// (AddLinearConstraint) needs no functor: any number of inputs, a constant Jacobian and no Hessian entries.
//
// Problems with the same structure can be stacked into one block-diagonal problem (Append), which is how many
// small problems are solved in one call. A Problem is not thread-safe to modify; its const evaluation methods
// are safe to call from several threads at once.
#pragma once

#include <Eigen/Core>
#include <array>
#include <limits>
#include <memory>
#include <string>
#include <type_traits>
#include <unsupported/Eigen/AutoDiff>
#include <utility>
#include <vector>

namespace rewam::solvers {

inline constexpr double kInfinity = std::numeric_limits<double>::infinity();
// Terms with more inputs than this carry first derivatives only (the nested dual numbers grow as N^2).
inline constexpr int kMaxSecondOrderInputs = 24;

// A contiguous range of variables: [offset, offset + size).
struct VariableBlock {
  int offset = 0;
  int size = 0;
  [[nodiscard]] int operator[](int i) const { return offset + i; }
  [[nodiscard]] VariableBlock Segment(int start, int n) const { return {offset + start, n}; }
  [[nodiscard]] VariableBlock Element(int i) const { return {offset + i, 1}; }
};

enum class TermKind { kResidual, kCost, kConstraint };

namespace internal {

// Type-erased evaluation of one term: values (M), Jacobian (M x N, row-major) and the M Hessians (M x N x N).
class TermEvaluator {
 public:
  virtual ~TermEvaluator() = default;
  [[nodiscard]] virtual int num_inputs() const = 0;
  [[nodiscard]] virtual int num_outputs() const = 0;
  [[nodiscard]] virtual bool has_second_order() const = 0;
  // `jacobian` and `hessians` may be null (not wanted). Returns false if the functor did, or if second order
  // was asked of a term without it.
  [[nodiscard]] virtual bool Evaluate(const double* x, double* values, double* jacobian,
                                      double* hessians) const = 0;
  [[nodiscard]] virtual std::unique_ptr<TermEvaluator> Clone() const = 0;
  // Values linear in the inputs (A x): the Hessians are zero, so a linear constraint adds no Hessian entries.
  [[nodiscard]] virtual bool is_linear() const { return false; }
};

// A linear term, values = A x (A: M x N, any N): constant Jacobian, zero Hessians.
class LinearTerm final : public TermEvaluator {
 public:
  explicit LinearTerm(Eigen::MatrixXd a) : a_(std::move(a)) {}
  [[nodiscard]] int num_inputs() const override { return static_cast<int>(a_.cols()); }
  [[nodiscard]] int num_outputs() const override { return static_cast<int>(a_.rows()); }
  [[nodiscard]] bool has_second_order() const override { return true; }
  [[nodiscard]] bool is_linear() const override { return true; }
  [[nodiscard]] std::unique_ptr<TermEvaluator> Clone() const override {
    return std::make_unique<LinearTerm>(*this);
  }
  [[nodiscard]] bool Evaluate(const double* x, double* values, double* jacobian,
                              double* hessians) const override;

 private:
  Eigen::MatrixXd a_;
};

template <typename T, int Size>
using Scratch = std::conditional_t<(sizeof(T) * Size <= 16384), std::array<T, Size>, std::vector<T>>;

template <typename T, int Size>
void PrepareScratch(std::array<T, Size>& /*unused*/) {}
template <typename T, int Size>
void PrepareScratch(std::vector<T>& v) {
  v.resize(Size);
}

template <int N, int M, typename Functor>
class AutoDiffTerm final : public TermEvaluator {
  static_assert(N > 0 && M > 0, "a term needs at least one input and one output");

 public:
  explicit AutoDiffTerm(Functor f) : f_(std::move(f)) {}
  [[nodiscard]] int num_inputs() const override { return N; }
  [[nodiscard]] int num_outputs() const override { return M; }
  [[nodiscard]] bool has_second_order() const override { return N <= kMaxSecondOrderInputs; }
  [[nodiscard]] std::unique_ptr<TermEvaluator> Clone() const override {
    return std::make_unique<AutoDiffTerm>(*this);
  }

  [[nodiscard]] bool Evaluate(const double* x, double* values, double* jacobian,
                              double* hessians) const override {
    if (hessians != nullptr) {
      if constexpr (N <= kMaxSecondOrderInputs) {
        return EvaluateSecond(x, values, jacobian, hessians);
      } else {
        return false;
      }
    }
    if (jacobian != nullptr) return EvaluateFirst(x, values, jacobian);
    return static_cast<bool>(f_(x, values));
  }

 private:
  using Jet = Eigen::AutoDiffScalar<Eigen::Matrix<double, N, 1>>;

  bool EvaluateFirst(const double* x, double* values, double* jacobian) const {
    Scratch<Jet, N> in;
    Scratch<Jet, M> out;
    PrepareScratch<Jet, N>(in);
    PrepareScratch<Jet, M>(out);
    for (int i = 0; i < N; ++i) in[i] = Jet(x[i], N, i);
    for (int k = 0; k < M; ++k) out[k] = Jet(0.0);
    if (!static_cast<bool>(f_(in.data(), out.data()))) return false;
    for (int k = 0; k < M; ++k) {
      values[k] = out[k].value();
      for (int i = 0; i < N; ++i) jacobian[k * N + i] = out[k].derivatives()(i);
    }
    return true;
  }

  template <int NN = N>
  std::enable_if_t<(NN <= kMaxSecondOrderInputs), bool> EvaluateSecond(const double* x, double* values,
                                                                       double* jacobian,
                                                                       double* hessians) const {
    using Jet2 = Eigen::AutoDiffScalar<Eigen::Matrix<Jet, N, 1>>;
    Scratch<Jet2, N> in;
    Scratch<Jet2, M> out;
    PrepareScratch<Jet2, N>(in);
    PrepareScratch<Jet2, M>(out);
    for (int i = 0; i < N; ++i) {
      in[i].value() = Jet(x[i], N, i);
      for (int j = 0; j < N; ++j) {
        in[i].derivatives()(j).value() = (i == j) ? 1.0 : 0.0;
        in[i].derivatives()(j).derivatives().setZero();
      }
    }
    for (int k = 0; k < M; ++k) {
      out[k].value() = Jet(0.0);
      for (int j = 0; j < N; ++j) out[k].derivatives()(j) = Jet(0.0);
    }
    if (!static_cast<bool>(f_(in.data(), out.data()))) return false;
    for (int k = 0; k < M; ++k) {
      values[k] = out[k].value().value();
      if (jacobian != nullptr) {
        for (int i = 0; i < N; ++i) jacobian[k * N + i] = out[k].value().derivatives()(i);
      }
      double* h = hessians + static_cast<std::size_t>(k) * N * N;
      for (int i = 0; i < N; ++i) {
        for (int j = 0; j < N; ++j) h[i * N + j] = out[k].derivatives()(i).derivatives()(j);
      }
    }
    return true;
  }

  Functor f_;
};

// A term whose input and output counts are known only at run time (N, M > 0): first derivatives only, from
// forward-mode dual numbers whose derivative vector has N entries (Der: a dynamic-size Eigen column vector,
// optionally with a fixed capacity, Eigen::Matrix<double, Eigen::Dynamic, 1, 0, Max, 1>, which keeps the duals
// off the heap). Slower per operation than AutoDiffTerm; for problems whose size is an option. A constant T(v) has
// no derivative entries, and Eigen's AutoDiffScalar does not resize one inside an expression of sized ones: a
// functor builds constants that enter expressions from an input (0.0 * x[0] + v) or with zero derivatives
// (T(v, Der::Zero(N))); a constant output is fine (its Jacobian row is 0).
template <typename Functor, typename Der = Eigen::VectorXd>
class DynamicAutoDiffTerm final : public TermEvaluator {
 public:
  DynamicAutoDiffTerm(Functor f, int n, int m) : f_(std::move(f)), n_(n), m_(m) {}
  [[nodiscard]] int num_inputs() const override { return n_; }
  [[nodiscard]] int num_outputs() const override { return m_; }
  [[nodiscard]] bool has_second_order() const override { return false; }
  [[nodiscard]] std::unique_ptr<TermEvaluator> Clone() const override {
    return std::make_unique<DynamicAutoDiffTerm>(*this);
  }
  [[nodiscard]] bool Evaluate(const double* x, double* values, double* jacobian, double* hessians) const override {
    if (hessians != nullptr) return false;
    if (jacobian == nullptr) return static_cast<bool>(f_(x, values));
    using Jet = Eigen::AutoDiffScalar<Der>;
    std::vector<Jet> in(static_cast<std::size_t>(n_)), out(static_cast<std::size_t>(m_));
    for (int i = 0; i < n_; ++i) in[static_cast<std::size_t>(i)] = Jet(x[i], n_, i);
    for (int k = 0; k < m_; ++k) out[static_cast<std::size_t>(k)] = Jet(0.0, Der::Zero(n_));
    if (!static_cast<bool>(f_(in.data(), out.data()))) return false;
    for (int k = 0; k < m_; ++k) {
      const Jet& o = out[static_cast<std::size_t>(k)];
      values[k] = o.value();
      // A constant output has no derivative entries.
      const bool has = o.derivatives().size() == n_;
      for (int i = 0; i < n_; ++i) jacobian[k * n_ + i] = has ? o.derivatives()(i) : 0.0;
    }
    return true;
  }

 private:
  Functor f_;
  int n_ = 0, m_ = 0;
};

}  // namespace internal

// One term as the problem stores it (a read-only view for backends and tools).
struct Term {
  TermKind kind = TermKind::kResidual;
  std::string name;
  std::vector<int> inputs;  // N distinct variable indices, in the functor's order
  int num_outputs = 0;
  int offset = 0;  // first row in the residual vector (residuals) or constraint vector (constraints)
  // First entry of its M x N block in the constraint Jacobian values (constraints only).
  int jacobian_offset = 0;
  std::unique_ptr<internal::TermEvaluator> evaluator;
};

struct Violation {
  // Max over bounds and constraint rows of the distance outside [lo, up]; inf if not finite.
  double worst = 0.0;
  std::string where;  // "variable 'name'[i]" or "constraint 'name'[k]", empty when worst == 0
};

class Problem {
 public:
  Problem();
  ~Problem();
  Problem(Problem&&) noexcept;
  Problem& operator=(Problem&&) noexcept;
  Problem(const Problem& other);  // deep copy (terms are cloned)
  Problem& operator=(const Problem& other);

  // ---- set-up ---------------------------------------------------------------------------------------------
  // Adds `size` variables with common bounds and initial value. Throws rewam::Error (naming the block) on
  // size < 1, NaN or lower > upper.
  VariableBlock AddVariables(const std::string& name, int size, double lower = -kInfinity,
                             double upper = kInfinity, double initial = 0.0);
  VariableBlock AddVariables(const std::string& name, const Eigen::VectorXd& initial,
                             const Eigen::VectorXd& lower, const Eigen::VectorXd& upper);
  void SetBounds(const VariableBlock& block, double lower, double upper);
  void SetInitialValues(const VariableBlock& block, const Eigen::VectorXd& values);

  // cost += 1/2 ||r(x_S)||^2, r with M entries.
  template <int N, int M, typename Functor>
  int AddResidual(const std::string& name, Functor f, const std::vector<VariableBlock>& inputs) {
    return AddTerm(TermKind::kResidual, name,
                   std::make_unique<internal::AutoDiffTerm<N, M, Functor>>(std::move(f)), inputs,
                   Eigen::VectorXd(), Eigen::VectorXd());
  }
  // cost += g(x_S), a general scalar (the functor writes out[0]).
  template <int N, typename Functor>
  int AddCost(const std::string& name, Functor f, const std::vector<VariableBlock>& inputs) {
    return AddTerm(TermKind::kCost, name,
                   std::make_unique<internal::AutoDiffTerm<N, 1, Functor>>(std::move(f)), inputs,
                   Eigen::VectorXd(), Eigen::VectorXd());
  }
  // lower <= c(x_S) <= upper, c with M rows (bounds of size M, +-inf allowed, lower == upper for an
  // equality).
  template <int N, int M, typename Functor>
  int AddConstraint(const std::string& name, Functor f, const std::vector<VariableBlock>& inputs,
                    const Eigen::VectorXd& lower, const Eigen::VectorXd& upper) {
    return AddTerm(TermKind::kConstraint, name,
                   std::make_unique<internal::AutoDiffTerm<N, M, Functor>>(std::move(f)), inputs, lower,
                   upper);
  }
  // The same bounds for every row.
  template <int N, int M, typename Functor>
  int AddConstraint(const std::string& name, Functor f, const std::vector<VariableBlock>& inputs,
                    double lower, double upper) {
    return AddConstraint<N, M>(name, std::move(f), inputs, Eigen::VectorXd::Constant(M, lower),
                               Eigen::VectorXd::Constant(M, upper));
  }

  // The same with N (the inputs' total size) and M known only at run time (DynamicAutoDiffTerm: first
  // derivatives only; Der as there).
  template <typename Der = Eigen::VectorXd, typename Functor>
  int AddDynamicResidual(const std::string& name, Functor f, const std::vector<VariableBlock>& inputs,
                         int num_outputs) {
    return AddTerm(
        TermKind::kResidual, name,
        std::make_unique<internal::DynamicAutoDiffTerm<Functor, Der>>(std::move(f), InputSize(inputs), num_outputs),
        inputs, Eigen::VectorXd(), Eigen::VectorXd());
  }
  template <typename Der = Eigen::VectorXd, typename Functor>
  int AddDynamicConstraint(const std::string& name, Functor f, const std::vector<VariableBlock>& inputs,
                           const Eigen::VectorXd& lower, const Eigen::VectorXd& upper) {
    return AddTerm(TermKind::kConstraint, name,
                   std::make_unique<internal::DynamicAutoDiffTerm<Functor, Der>>(std::move(f), InputSize(inputs),
                                                                                 static_cast<int>(lower.size())),
                   inputs, lower, upper);
  }

  // lower <= A x_S <= upper, a linear constraint of M = A.rows() rows on N = A.cols() inputs (any N: no
  // automatic differentiation, constant Jacobian, and no Hessian entries, so a long dense row adds nothing to
  // the Hessian's pattern). Throws rewam::Error on a non-finite A or as AddConstraint.
  int AddLinearConstraint(const std::string& name, const Eigen::MatrixXd& a,
                          const std::vector<VariableBlock>& inputs, const Eigen::VectorXd& lower,
                          const Eigen::VectorXd& upper);

  // Appends a copy of `other` with its variables shifted behind this problem's (block-diagonal stacking:
  // costs add, constraints are stacked). Returns the offset of `other`'s first variable; term names get
  // `prefix`.
  int Append(const Problem& other, const std::string& prefix = "");

  // ---- sizes and structure --------------------------------------------------------------------------------
  [[nodiscard]] int num_variables() const { return static_cast<int>(lower_.size()); }
  [[nodiscard]] int num_constraints() const { return static_cast<int>(constraint_lower_.size()); }
  [[nodiscard]] int num_residuals() const { return num_residuals_; }
  [[nodiscard]] int num_equalities() const;
  [[nodiscard]] int num_inequalities() const { return num_constraints() - num_equalities(); }
  [[nodiscard]] bool has_general_costs() const;
  [[nodiscard]] bool has_second_order() const;  // every term can give exact Hessians
  [[nodiscard]] const Eigen::VectorXd& lower() const { return lower_; }
  [[nodiscard]] const Eigen::VectorXd& upper() const { return upper_; }
  [[nodiscard]] const Eigen::VectorXd& initial() const { return initial_; }
  [[nodiscard]] const Eigen::VectorXd& constraint_lower() const { return constraint_lower_; }
  [[nodiscard]] const Eigen::VectorXd& constraint_upper() const { return constraint_upper_; }
  [[nodiscard]] const std::vector<Term>& terms() const { return terms_; }
  // Name of the variable / constraint row, for messages: "block[i]".
  [[nodiscard]] std::string VariableName(int index) const;
  [[nodiscard]] std::string ConstraintName(int row) const;
  // Constraint Jacobian in triplet form (row, column), fixed at set-up.
  [[nodiscard]] const std::vector<int>& jacobian_rows() const { return jacobian_rows_; }
  [[nodiscard]] const std::vector<int>& jacobian_cols() const { return jacobian_cols_; }
  // Lower triangle (row >= column) of the Lagrangian Hessian, duplicates merged. Built on first use (only
  // backends given Hessian values need it: Ceres and NLopt never do), thread-safe.
  [[nodiscard]] const std::vector<int>& hessian_rows() const;
  [[nodiscard]] const std::vector<int>& hessian_cols() const;

  // ---- evaluation (x has num_variables() entries; false if a functor failed or a value is not finite) -----
  [[nodiscard]] bool EvalCost(const double* x, double* cost) const;
  [[nodiscard]] bool EvalCostGradient(const double* x, double* cost, double* gradient) const;
  [[nodiscard]] bool EvalConstraints(const double* x, double* c) const;
  // Values in the order of jacobian_rows()/jacobian_cols(); `c` may be null.
  [[nodiscard]] bool EvalConstraintJacobian(const double* x, double* c, double* values) const;
  // Values in the order of hessian_rows()/hessian_cols(): sigma * Hess f + sum_i lambda_i Hess c_i.
  [[nodiscard]] bool EvalHessian(const double* x, double sigma, const double* lambda, double* values) const;
  // The Gauss-Newton approximation in the same pattern: sigma * sum over residual terms of J^T J; constraint
  // curvature is left out. Positive semidefinite, and needs only first derivatives (any N). For least-squares
  // problems only: false when the problem has a general cost term, or as EvalHessian.
  [[nodiscard]] bool EvalGaussNewtonHessian(const double* x, double sigma, double* values) const;
  // Worst bound or constraint violation at x, computed here, independently of any backend.
  [[nodiscard]] Violation EvalViolation(const double* x) const;

 private:
  static int InputSize(const std::vector<VariableBlock>& inputs) {
    int n = 0;
    for (const VariableBlock& b : inputs) n += b.size;
    return n;
  }
  int AddTerm(TermKind kind, const std::string& name, std::unique_ptr<internal::TermEvaluator> evaluator,
              const std::vector<VariableBlock>& inputs, const Eigen::VectorXd& lower,
              const Eigen::VectorXd& upper);
  struct HessianIndex;
  // The Hessian pattern and, per term, its local lower triangle (i >= j, row-major) -> entry of the values.
  const HessianIndex& Hessian() const;

  struct BlockInfo {
    std::string name;
    VariableBlock range;
  };
  std::vector<BlockInfo> blocks_;
  Eigen::VectorXd lower_, upper_, initial_;
  Eigen::VectorXd constraint_lower_, constraint_upper_;
  std::vector<Term> terms_;
  std::vector<int> constraint_term_of_row_;
  int num_residuals_ = 0;
  // Scratch sizes over terms (doubles): inputs + values; + first derivatives; + second derivatives. Each
  // evaluation allocates only what it uses (a shooting term's N * N * M is about 100,000, its N * M 5,000).
  int max_value_size_ = 0;        // max N + M
  int max_first_order_size_ = 0;  // max N + M + N * M
  int max_term_size_ = 0;         // max N + M + N * M + N * N * M
  std::vector<int> jacobian_rows_, jacobian_cols_;
  std::unique_ptr<HessianIndex> hessian_index_;  // built by Hessian()
};

// Finite-difference check of every derivative the problem provides, at x (central differences of step h).
struct DerivativeCheck {
  double gradient_error = 0.0;  // max |analytic - numeric| / max(1, |numeric|)
  double jacobian_error = 0.0;
  double hessian_error = 0.0;  // of the Lagrangian with the given sigma, lambda; 0 when not second order
  std::string worst;           // where the largest error was
};
[[nodiscard]] DerivativeCheck CheckDerivatives(const Problem& problem, const Eigen::VectorXd& x,
                                               double h = 1e-6, double sigma = 1.0,
                                               const Eigen::VectorXd& lambda = {});

}  // namespace rewam::solvers
