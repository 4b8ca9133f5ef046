#include "rewam/solvers/problem.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <mutex>
#include <sstream>

#include "rewam/core/error.h"

namespace rewam::solvers {

struct Problem::HessianIndex {
  std::once_flag built;
  bool done = false;  // set inside `built`: AddTerm replaces only an index that was built
  std::vector<int> rows, cols;
  std::vector<std::vector<int>> slots;  // per term (empty for terms without second derivatives)
};

namespace {

bool AllFinite(const double* v, int n) {
  for (int i = 0; i < n; ++i) {
    if (!std::isfinite(v[i])) return false;
  }
  return true;
}

// Gathers the term's inputs from the full x.
void Gather(const Term& t, const double* x, double* local) {
  for (std::size_t i = 0; i < t.inputs.size(); ++i) local[i] = x[t.inputs[i]];
}

}  // namespace

Problem::Problem() : hessian_index_(std::make_unique<HessianIndex>()) {}
Problem::~Problem() = default;
Problem::Problem(Problem&&) noexcept = default;
Problem& Problem::operator=(Problem&&) noexcept = default;

Problem::Problem(const Problem& other)
    : blocks_(other.blocks_),
      lower_(other.lower_),
      upper_(other.upper_),
      initial_(other.initial_),
      constraint_lower_(other.constraint_lower_),
      constraint_upper_(other.constraint_upper_),
      constraint_term_of_row_(other.constraint_term_of_row_),
      num_residuals_(other.num_residuals_),
      max_value_size_(other.max_value_size_),
      max_first_order_size_(other.max_first_order_size_),
      max_term_size_(other.max_term_size_),
      jacobian_rows_(other.jacobian_rows_),
      jacobian_cols_(other.jacobian_cols_),
      hessian_index_(std::make_unique<HessianIndex>()) {
  terms_.reserve(other.terms_.size());
  for (const Term& t : other.terms_) {
    Term c;
    c.kind = t.kind;
    c.name = t.name;
    c.inputs = t.inputs;
    c.num_outputs = t.num_outputs;
    c.offset = t.offset;
    c.jacobian_offset = t.jacobian_offset;
    c.evaluator = t.evaluator->Clone();
    terms_.push_back(std::move(c));
  }
}

Problem& Problem::operator=(const Problem& other) {
  if (this != &other) *this = Problem(other);
  return *this;
}

VariableBlock Problem::AddVariables(const std::string& name, int size, double lower, double upper,
                                    double initial) {
  if (size < 1) throw Error("variable block '" + name + "': size must be at least 1");
  return AddVariables(name, Eigen::VectorXd::Constant(size, initial), Eigen::VectorXd::Constant(size, lower),
                      Eigen::VectorXd::Constant(size, upper));
}

VariableBlock Problem::AddVariables(const std::string& name, const Eigen::VectorXd& initial,
                                    const Eigen::VectorXd& lower, const Eigen::VectorXd& upper) {
  const int size = static_cast<int>(initial.size());
  if (size < 1) throw Error("variable block '" + name + "': size must be at least 1");
  if (lower.size() != size || upper.size() != size) {
    throw Error("variable block '" + name + "': lower, upper and initial must have the same size");
  }
  for (int i = 0; i < size; ++i) {
    if (std::isnan(lower[i]) || std::isnan(upper[i]) || lower[i] > upper[i]) {
      throw Error("variable block '" + name + "'[" + std::to_string(i) +
                  "]: bounds must satisfy lower <= upper");
    }
    if (!std::isfinite(initial[i])) {
      throw Error("variable block '" + name + "'[" + std::to_string(i) + "]: initial value must be finite");
    }
  }
  VariableBlock block{num_variables(), size};
  blocks_.push_back({name, block});
  const int n = num_variables() + size;
  lower_.conservativeResize(n);
  upper_.conservativeResize(n);
  initial_.conservativeResize(n);
  lower_.segment(block.offset, size) = lower;
  upper_.segment(block.offset, size) = upper;
  initial_.segment(block.offset, size) = initial;
  return block;
}

void Problem::SetBounds(const VariableBlock& block, double lower, double upper) {
  if (block.offset < 0 || block.size < 0 || block.offset + block.size > num_variables()) {
    throw Error("SetBounds: variable range outside the problem");
  }
  if (std::isnan(lower) || std::isnan(upper) || lower > upper) {
    throw Error("SetBounds: bounds must satisfy lower <= upper (" + VariableName(block.offset) + ")");
  }
  lower_.segment(block.offset, block.size).setConstant(lower);
  upper_.segment(block.offset, block.size).setConstant(upper);
}

void Problem::SetInitialValues(const VariableBlock& block, const Eigen::VectorXd& values) {
  if (block.offset < 0 || block.offset + block.size > num_variables() || values.size() != block.size) {
    throw Error("SetInitialValues: values do not match the variable range");
  }
  if (!values.allFinite()) throw Error("SetInitialValues: initial values must be finite");
  initial_.segment(block.offset, block.size) = values;
}

namespace internal {
bool LinearTerm::Evaluate(const double* x, double* values, double* jacobian, double* hessians) const {
  const Eigen::Index m = a_.rows(), n = a_.cols();
  Eigen::Map<Eigen::VectorXd>(values, m).noalias() = a_ * Eigen::Map<const Eigen::VectorXd>(x, n);
  if (jacobian != nullptr) {
    Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(jacobian, m, n) = a_;
  }
  if (hessians != nullptr) std::fill(hessians, hessians + m * n * n, 0.0);
  return true;
}
}  // namespace internal

int Problem::AddLinearConstraint(const std::string& name, const Eigen::MatrixXd& a,
                                 const std::vector<VariableBlock>& inputs, const Eigen::VectorXd& lower,
                                 const Eigen::VectorXd& upper) {
  if (a.rows() < 1 || a.cols() < 1) throw Error("term '" + name + "': a linear constraint needs a non-empty A");
  if (!a.allFinite()) throw Error("term '" + name + "': the coefficients A must be finite");
  return AddTerm(TermKind::kConstraint, name, std::make_unique<internal::LinearTerm>(a), inputs, lower, upper);
}

const Problem::HessianIndex& Problem::Hessian() const {
  HessianIndex& h = *hessian_index_;
  std::call_once(h.built, [&] {
    // Per row, its (column, entry) pairs so far: rows hold a few dozen entries, so a linear search beats a hash
    // map (which cost 2.7 M instructions per refinement problem, 4% of an Ipopt refinement).
    std::vector<std::vector<std::pair<int, int>>> row_entries(static_cast<size_t>(num_variables()));
    const auto entry = [&](int row, int col) {
      std::vector<std::pair<int, int>>& r = row_entries[static_cast<size_t>(row)];
      for (const auto& [c, e] : r)
        if (c == col) return e;
      const int e = static_cast<int>(h.rows.size());
      r.emplace_back(col, e);
      h.rows.push_back(row);
      h.cols.push_back(col);
      return e;
    };
    h.slots.assign(terms_.size(), {});
    for (size_t k = 0; k < terms_.size(); ++k) {
      const Term& t = terms_[k];
      // Terms with second derivatives, and every residual term (its Gauss-Newton block J^T J needs none).
      if (!t.evaluator->has_second_order() && t.kind != TermKind::kResidual) continue;
      // A linear constraint's Hessian is zero: no entries (its dense rows would fill the pattern).
      if (t.evaluator->is_linear() && t.kind == TermKind::kConstraint) continue;
      const int n = static_cast<int>(t.inputs.size());
      std::vector<int>& slots = h.slots[k];
      slots.reserve(static_cast<std::size_t>(n) * (n + 1) / 2);
      for (int i = 0; i < n; ++i) {
        for (int j = 0; j <= i; ++j) {
          slots.push_back(entry(std::max(t.inputs[i], t.inputs[j]), std::min(t.inputs[i], t.inputs[j])));
        }
      }
    }
    h.done = true;
  });
  return h;
}

const std::vector<int>& Problem::hessian_rows() const { return Hessian().rows; }
const std::vector<int>& Problem::hessian_cols() const { return Hessian().cols; }

int Problem::AddTerm(TermKind kind, const std::string& name,
                     std::unique_ptr<internal::TermEvaluator> evaluator,
                     const std::vector<VariableBlock>& inputs, const Eigen::VectorXd& lower,
                     const Eigen::VectorXd& upper) {
  const std::string what = "term '" + name + "'";
  Term t;
  t.kind = kind;
  t.name = name;
  for (const VariableBlock& b : inputs) {
    if (b.size < 0 || b.offset < 0 || b.offset + b.size > num_variables()) {
      throw Error(what + ": an input range lies outside the problem's " + std::to_string(num_variables()) +
                  " variables");
    }
    for (int i = 0; i < b.size; ++i) t.inputs.push_back(b.offset + i);
  }
  const int n = evaluator->num_inputs();
  const int m = evaluator->num_outputs();
  if (static_cast<int>(t.inputs.size()) != n) {
    throw Error(what + ": the functor takes " + std::to_string(n) + " inputs but the variable blocks give " +
                std::to_string(t.inputs.size()));
  }
  std::vector<int> sorted = t.inputs;
  std::sort(sorted.begin(), sorted.end());
  if (std::adjacent_find(sorted.begin(), sorted.end()) != sorted.end()) {
    throw Error(what + ": a variable appears twice among its inputs");
  }
  t.num_outputs = m;
  if (kind == TermKind::kConstraint) {
    if (lower.size() != m || upper.size() != m) {
      throw Error(what + ": lower and upper bounds need " + std::to_string(m) + " entries");
    }
    for (int k = 0; k < m; ++k) {
      if (std::isnan(lower[k]) || std::isnan(upper[k]) || lower[k] > upper[k] || lower[k] == kInfinity ||
          upper[k] == -kInfinity) {
        throw Error(what + "[" + std::to_string(k) +
                    "]: bounds must satisfy lower <= upper, finite on one side");
      }
    }
    t.offset = num_constraints();
    t.jacobian_offset = static_cast<int>(jacobian_rows_.size());
    const int rows = num_constraints() + m;
    constraint_lower_.conservativeResize(rows);
    constraint_upper_.conservativeResize(rows);
    constraint_lower_.tail(m) = lower;
    constraint_upper_.tail(m) = upper;
    for (int k = 0; k < m; ++k) {
      constraint_term_of_row_.push_back(static_cast<int>(terms_.size()));
      for (int i = 0; i < n; ++i) {
        jacobian_rows_.push_back(t.offset + k);
        jacobian_cols_.push_back(t.inputs[i]);
      }
    }
  } else if (kind == TermKind::kResidual) {
    t.offset = num_residuals_;
    num_residuals_ += m;
  }
  max_value_size_ = std::max(max_value_size_, n + m);
  max_first_order_size_ = std::max(max_first_order_size_, n * m + m + n);
  // EvalHessian skips linear constraints, so their (zero) second derivatives need no scratch.
  if (!(evaluator->is_linear() && kind == TermKind::kConstraint)) {
    max_term_size_ = std::max(max_term_size_, n * n * m + n * m + m + n);
  }
  t.evaluator = std::move(evaluator);
  terms_.push_back(std::move(t));
  if (hessian_index_ == nullptr || hessian_index_->done) hessian_index_ = std::make_unique<HessianIndex>();
  return static_cast<int>(terms_.size()) - 1;
}

int Problem::Append(const Problem& other, const std::string& prefix) {
  const int shift = num_variables();
  for (const BlockInfo& b : other.blocks_) {
    VariableBlock r = b.range;
    AddVariables(prefix + b.name, other.initial_.segment(r.offset, r.size),
                 other.lower_.segment(r.offset, r.size), other.upper_.segment(r.offset, r.size));
  }
  for (const Term& t : other.terms_) {
    std::vector<VariableBlock> inputs;
    inputs.reserve(t.inputs.size());
    for (int i : t.inputs) inputs.push_back({i + shift, 1});
    Eigen::VectorXd lo, up;
    if (t.kind == TermKind::kConstraint) {
      lo = other.constraint_lower_.segment(t.offset, t.num_outputs);
      up = other.constraint_upper_.segment(t.offset, t.num_outputs);
    }
    AddTerm(t.kind, prefix + t.name, t.evaluator->Clone(), inputs, lo, up);
  }
  return shift;
}

int Problem::num_equalities() const {
  int count = 0;
  for (int i = 0; i < num_constraints(); ++i) count += constraint_lower_[i] == constraint_upper_[i] ? 1 : 0;
  return count;
}

bool Problem::has_general_costs() const {
  return std::any_of(terms_.begin(), terms_.end(), [](const Term& t) { return t.kind == TermKind::kCost; });
}

bool Problem::has_second_order() const {
  return std::all_of(terms_.begin(), terms_.end(),
                     [](const Term& t) { return t.evaluator->has_second_order(); });
}

std::string Problem::VariableName(int index) const {
  for (const BlockInfo& b : blocks_) {
    if (index >= b.range.offset && index < b.range.offset + b.range.size) {
      return "variable '" + b.name + "'[" + std::to_string(index - b.range.offset) + "]";
    }
  }
  return "variable " + std::to_string(index);
}

std::string Problem::ConstraintName(int row) const {
  if (row < 0 || row >= num_constraints()) return "constraint row " + std::to_string(row);
  const Term& t = terms_[constraint_term_of_row_[row]];
  return "constraint '" + t.name + "'[" + std::to_string(row - t.offset) + "]";
}

bool Problem::EvalCost(const double* x, double* cost) const {
  std::vector<double> scratch(static_cast<std::size_t>(max_value_size_) + 1);
  double f = 0.0;
  for (const Term& t : terms_) {
    if (t.kind == TermKind::kConstraint) continue;
    double* local = scratch.data();
    double* values = local + t.inputs.size();
    Gather(t, x, local);
    if (!t.evaluator->Evaluate(local, values, nullptr, nullptr)) return false;
    if (t.kind == TermKind::kCost) {
      f += values[0];
    } else {
      for (int k = 0; k < t.num_outputs; ++k) f += 0.5 * values[k] * values[k];
    }
  }
  *cost = f;
  return std::isfinite(f);
}

bool Problem::EvalCostGradient(const double* x, double* cost, double* gradient) const {
  std::vector<double> scratch(static_cast<std::size_t>(max_first_order_size_) + 1);
  std::fill(gradient, gradient + num_variables(), 0.0);
  double f = 0.0;
  for (const Term& t : terms_) {
    if (t.kind == TermKind::kConstraint) continue;
    const int n = static_cast<int>(t.inputs.size());
    const int m = t.num_outputs;
    double* local = scratch.data();
    double* values = local + n;
    double* jac = values + m;
    Gather(t, x, local);
    if (!t.evaluator->Evaluate(local, values, jac, nullptr)) return false;
    if (t.kind == TermKind::kCost) {
      f += values[0];
      for (int i = 0; i < n; ++i) gradient[t.inputs[i]] += jac[i];
    } else {
      for (int k = 0; k < m; ++k) {
        f += 0.5 * values[k] * values[k];
        for (int i = 0; i < n; ++i) gradient[t.inputs[i]] += values[k] * jac[k * n + i];
      }
    }
  }
  if (cost != nullptr) *cost = f;
  return std::isfinite(f) && AllFinite(gradient, num_variables());
}

bool Problem::EvalConstraints(const double* x, double* c) const {
  std::vector<double> local(static_cast<std::size_t>(max_value_size_) + 1);
  for (const Term& t : terms_) {
    if (t.kind != TermKind::kConstraint) continue;
    Gather(t, x, local.data());
    if (!t.evaluator->Evaluate(local.data(), c + t.offset, nullptr, nullptr)) return false;
  }
  return AllFinite(c, num_constraints());
}

bool Problem::EvalConstraintJacobian(const double* x, double* c, double* values) const {
  std::vector<double> scratch(static_cast<std::size_t>(max_first_order_size_) + 1);
  for (const Term& t : terms_) {
    if (t.kind != TermKind::kConstraint) continue;
    double* local = scratch.data();
    double* out = local + t.inputs.size();
    Gather(t, x, local);
    if (!t.evaluator->Evaluate(local, c != nullptr ? c + t.offset : out, values + t.jacobian_offset,
                               nullptr)) {
      return false;
    }
  }
  return AllFinite(values, static_cast<int>(jacobian_rows_.size())) &&
         (c == nullptr || AllFinite(c, num_constraints()));
}

bool Problem::EvalHessian(const double* x, double sigma, const double* lambda, double* values) const {
  const HessianIndex& index = Hessian();
  std::fill(values, values + index.rows.size(), 0.0);
  std::vector<double> scratch(static_cast<std::size_t>(max_term_size_) + 1);
  for (size_t term = 0; term < terms_.size(); ++term) {
    const Term& t = terms_[term];
    if (t.evaluator->is_linear() && t.kind == TermKind::kConstraint) continue;  // zero Hessian, no entries
    const std::vector<int>& slots = index.slots[term];
    const int n = static_cast<int>(t.inputs.size());
    const int m = t.num_outputs;
    double* local = scratch.data();
    double* out = local + n;
    double* jac = out + m;
    double* hess = jac + n * m;
    Gather(t, x, local);
    if (!t.evaluator->Evaluate(local, out, jac, hess)) return false;
    int slot = 0;
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j <= i; ++j, ++slot) {
        double h = 0.0;
        if (t.kind == TermKind::kCost) {
          h = sigma * hess[i * n + j];
        } else if (t.kind == TermKind::kResidual) {
          for (int k = 0; k < m; ++k) {
            h += jac[k * n + i] * jac[k * n + j] + out[k] * hess[(k * n + i) * n + j];
          }
          h *= sigma;
        } else {
          for (int k = 0; k < m; ++k) h += lambda[t.offset + k] * hess[(k * n + i) * n + j];
        }
        values[slots[static_cast<size_t>(slot)]] += h;
      }
    }
  }
  return AllFinite(values, static_cast<int>(index.rows.size()));
}

bool Problem::EvalGaussNewtonHessian(const double* x, double sigma, double* values) const {
  const HessianIndex& index = Hessian();
  std::fill(values, values + index.rows.size(), 0.0);
  std::vector<double> scratch(static_cast<std::size_t>(max_first_order_size_) + 1);
  for (size_t term = 0; term < terms_.size(); ++term) {
    const Term& t = terms_[term];
    const std::vector<int>& slots = index.slots[term];
    if (t.kind == TermKind::kConstraint) continue;  // constraint curvature is left out
    if (t.kind == TermKind::kCost) return false;     // not a least-squares problem
    const int n = static_cast<int>(t.inputs.size());
    const int m = t.num_outputs;
    double* local = scratch.data();
    double* out = local + n;
    double* jac = out + m;
    Gather(t, x, local);
    if (!t.evaluator->Evaluate(local, out, jac, nullptr)) return false;
    int slot = 0;
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j <= i; ++j, ++slot) {
        double h = 0.0;
        for (int k = 0; k < m; ++k) h += jac[k * n + i] * jac[k * n + j];
        values[slots[static_cast<size_t>(slot)]] += sigma * h;
      }
    }
  }
  return AllFinite(values, static_cast<int>(index.rows.size()));
}

Violation Problem::EvalViolation(const double* x) const {
  Violation v;
  auto consider = [&v](double amount, auto&& where) {
    if (!(amount <= v.worst)) {  // also catches NaN
      v.worst = std::isnan(amount) ? kInfinity : amount;
      v.where = where();
    }
  };
  for (int i = 0; i < num_variables(); ++i) {
    const double amount =
        std::isfinite(x[i]) ? std::max({0.0, lower_[i] - x[i], x[i] - upper_[i]}) : kInfinity;
    if (amount > 0.0 || std::isnan(amount)) consider(amount, [&] { return VariableName(i); });
  }
  if (num_constraints() > 0) {
    std::vector<double> c(static_cast<std::size_t>(num_constraints()));
    if (!EvalConstraints(x, c.data())) {
      // Find the offending rows one by one: a failed or non-finite evaluation counts as infinitely violated.
      std::fill(c.begin(), c.end(), std::numeric_limits<double>::quiet_NaN());
      std::vector<double> local(static_cast<std::size_t>(max_value_size_) + 1);
      for (const Term& t : terms_) {
        if (t.kind != TermKind::kConstraint) continue;
        Gather(t, x, local.data());
        if (!t.evaluator->Evaluate(local.data(), c.data() + t.offset, nullptr, nullptr)) {
          std::fill(c.begin() + t.offset, c.begin() + t.offset + t.num_outputs,
                    std::numeric_limits<double>::quiet_NaN());
        }
      }
    }
    for (int r = 0; r < num_constraints(); ++r) {
      const double amount = std::isfinite(c[r])
                                ? std::max({0.0, constraint_lower_[r] - c[r], c[r] - constraint_upper_[r]})
                                : kInfinity;
      if (amount > 0.0) consider(amount, [&] { return ConstraintName(r); });
    }
  }
  return v;
}

DerivativeCheck CheckDerivatives(const Problem& problem, const Eigen::VectorXd& x, double h, double sigma,
                                 const Eigen::VectorXd& lambda) {
  const int n = problem.num_variables();
  const int m = problem.num_constraints();
  if (x.size() != n) throw Error("CheckDerivatives: x must have num_variables() entries");
  if (!(h > 0.0)) throw Error("CheckDerivatives: step h must be positive");
  Eigen::VectorXd lam = lambda.size() == m ? lambda : Eigen::VectorXd::Ones(m);
  DerivativeCheck check;
  auto rel = [](double analytic, double numeric) {
    return std::abs(analytic - numeric) / std::max(1.0, std::abs(numeric));
  };
  auto fail = [&](const std::string& where) {
    check.gradient_error = check.jacobian_error = check.hessian_error = kInfinity;
    check.worst = where;
    return check;
  };
  // Gradient and Jacobian (dense) at x.
  Eigen::VectorXd grad(n);
  double f = 0.0;
  if (!problem.EvalCostGradient(x.data(), &f, grad.data())) return fail("cost gradient at x");
  std::vector<double> jac_values(problem.jacobian_rows().size());
  Eigen::MatrixXd jac = Eigen::MatrixXd::Zero(m, n);
  if (m > 0) {
    if (!problem.EvalConstraintJacobian(x.data(), nullptr, jac_values.data())) return fail("jacobian at x");
    for (std::size_t e = 0; e < jac_values.size(); ++e) {
      jac(problem.jacobian_rows()[e], problem.jacobian_cols()[e]) += jac_values[e];
    }
  }
  Eigen::MatrixXd hess = Eigen::MatrixXd::Zero(n, n);
  const bool second = problem.has_second_order();
  if (second) {
    std::vector<double> hv(problem.hessian_rows().size());
    if (!problem.EvalHessian(x.data(), sigma, lam.data(), hv.data())) return fail("hessian at x");
    for (std::size_t e = 0; e < hv.size(); ++e) {
      const int r = problem.hessian_rows()[e], c = problem.hessian_cols()[e];
      hess(r, c) += hv[e];
      if (r != c) hess(c, r) += hv[e];
    }
  }
  Eigen::VectorXd xp = x, xm = x;
  Eigen::VectorXd cp(m), cm(m), gp(n), gm(n);
  std::vector<double> jp(jac_values.size()), jm(jac_values.size());
  for (int j = 0; j < n; ++j) {
    xp = x;
    xm = x;
    xp[j] += h;
    xm[j] -= h;
    double fp = 0.0, fm = 0.0;
    if (!problem.EvalCost(xp.data(), &fp) || !problem.EvalCost(xm.data(), &fm)) return fail("cost near x");
    const double e_grad = rel(grad[j], (fp - fm) / (2.0 * h));
    if (e_grad > check.gradient_error) {
      check.gradient_error = e_grad;
      check.worst = "gradient wrt " + problem.VariableName(j);
    }
    if (m > 0) {
      if (!problem.EvalConstraints(xp.data(), cp.data()) || !problem.EvalConstraints(xm.data(), cm.data())) {
        return fail("constraints near x");
      }
      for (int i = 0; i < m; ++i) {
        const double e = rel(jac(i, j), (cp[i] - cm[i]) / (2.0 * h));
        if (e > check.jacobian_error) {
          check.jacobian_error = e;
          check.worst = "jacobian of " + problem.ConstraintName(i) + " wrt " + problem.VariableName(j);
        }
      }
    }
    if (second) {
      // Column j of the Lagrangian Hessian from differences of the analytic gradient of sigma f + lambda^T c.
      if (!problem.EvalCostGradient(xp.data(), nullptr, gp.data()) ||
          !problem.EvalCostGradient(xm.data(), nullptr, gm.data())) {
        return fail("gradient near x");
      }
      Eigen::VectorXd column = sigma * (gp - gm);
      if (m > 0) {
        if (!problem.EvalConstraintJacobian(xp.data(), nullptr, jp.data()) ||
            !problem.EvalConstraintJacobian(xm.data(), nullptr, jm.data())) {
          return fail("jacobian near x");
        }
        for (std::size_t e = 0; e < jp.size(); ++e) {
          column[problem.jacobian_cols()[e]] += lam[problem.jacobian_rows()[e]] * (jp[e] - jm[e]);
        }
      }
      column /= 2.0 * h;
      for (int i = 0; i < n; ++i) {
        const double e = rel(hess(i, j), column[i]);
        if (e > check.hessian_error) {
          check.hessian_error = e;
          check.worst = "hessian entry (" + problem.VariableName(i) + ", " + problem.VariableName(j) + ")";
        }
      }
    }
  }
  return check;
}

}  // namespace rewam::solvers
