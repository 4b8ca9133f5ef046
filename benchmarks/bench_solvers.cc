// bench_solvers: time per solve for every backend on HS071 and on the 40-step kinematic-bicycle problem, set-up and
// solve split; where Ipopt's fixed per-solve cost goes; what amortises it (reusing the IpoptApplication, stacking many
// small problems into one block-diagonal NLP). A reporting program, not a test: it prints a self-describing table
// (host, versions, repeats) with medians and p95 of one run.
//
//   bench_solvers [--repeats N] [--slow-repeats M] [--only hs071|bicycle|ipopt|batch]
#include <sys/utsname.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <fstream>
#include <string>
#include <vector>

#include "rewam/solvers/build_info.h"
#include "rewam/solvers/examples.h"
#include "rewam/solvers/solver.h"

namespace {

using namespace rewam::solvers;  // NOLINT: a program, not a library
using Clock = std::chrono::steady_clock;

struct Stats {
  double median = 0, p95 = 0;
};
Stats Summarise(std::vector<double> v) {
  Stats s;
  if (v.empty()) return s;
  std::sort(v.begin(), v.end());
  auto at = [&](double q) {
    const double pos = q * static_cast<double>(v.size() - 1);
    const std::size_t lo = static_cast<std::size_t>(std::floor(pos));
    const std::size_t hi = std::min(v.size() - 1, lo + 1);
    return v[lo] + (pos - static_cast<double>(lo)) * (v[hi] - v[lo]);
  };
  s.median = at(0.5);
  s.p95 = at(0.95);
  return s;
}

struct Row {
  std::string problem, setting;
  int repeats = 0;
  Stats total_ms, setup_ms, solve_ms;
  int iterations = 0;
  std::string status;
  double cost = 0;
  double per_problem_ms = 0;  // median total / problems in the NLP
  std::string note;
};

std::vector<Row> g_rows;

void PrintRow(const Row& r) {
  std::printf("%-22s %-34s %4d %9.3f %9.3f %9.3f %9.3f %9.3f %5d %-11s %12.6g  %s\n", r.problem.c_str(),
              r.setting.c_str(), r.repeats, r.total_ms.median, r.total_ms.p95, r.setup_ms.median, r.solve_ms.median,
              r.per_problem_ms, r.iterations, r.status.c_str(), r.cost, r.note.c_str());
  std::fflush(stdout);
}

void Header(const char* title) {
  std::printf("\n## %s\n%-22s %-34s %4s %9s %9s %9s %9s %9s %5s %-11s %12s  %s\n", title, "problem", "setting", "n",
              "total_med", "total_p95", "setup_med", "solve_med", "per_prob", "iter", "status", "cost", "note");
}

// Runs `repeats` solves of `problem` on `solver` (the same object, so reuse shows) and records a row.
Row Measure(const std::string& problem_name, const std::string& setting, Solver& solver, const Problem& problem,
            const SolverOptions& options, int repeats, int problems_in_nlp = 1, std::vector<Result>* keep = nullptr) {
  Row row;
  row.problem = problem_name;
  row.setting = setting;
  if (std::optional<std::string> why = solver.WhyCannotSolve(problem, options)) {
    row.status = "skipped";
    row.note = *why;
    PrintRow(row);
    g_rows.push_back(row);
    return row;
  }
  std::vector<double> total, setup, solve;
  Result last;
  for (int i = 0; i < repeats; ++i) {
    const Clock::time_point t0 = Clock::now();
    last = solver.Solve(problem, options);
    total.push_back(1e3 * std::chrono::duration<double>(Clock::now() - t0).count());
    setup.push_back(1e3 * last.setup_seconds);
    solve.push_back(1e3 * last.solve_seconds);
    if (keep != nullptr) keep->push_back(last);
  }
  row.repeats = repeats;
  row.total_ms = Summarise(total);
  row.setup_ms = Summarise(setup);
  row.solve_ms = Summarise(solve);
  row.iterations = last.iterations;
  row.status = ToString(last.status);
  std::replace(row.status.begin(), row.status.end(), ' ', '_');
  row.cost = last.cost;
  row.per_problem_ms = row.total_ms.median / problems_in_nlp;
  PrintRow(row);
  g_rows.push_back(row);
  return row;
}

struct Setting {
  std::string label;
  BackendKind kind;
  SolverOptions options;
};

std::vector<Setting> Settings() {
  std::vector<Setting> s;
  SolverOptions o;
  o.ipopt.hessian = IpoptOptions::Hessian::kExact;
  o.ipopt.reuse_application = false;
  s.push_back({"ipopt exact, new application", BackendKind::kIpopt, o});
  o.ipopt.reuse_application = true;
  s.push_back({"ipopt exact, reused application", BackendKind::kIpopt, o});
  o.ipopt.hessian = IpoptOptions::Hessian::kLimitedMemory;
  s.push_back({"ipopt L-BFGS, reused application", BackendKind::kIpopt, o});
  o = SolverOptions{};
  o.nlopt.algorithm = NloptOptions::Algorithm::kSlsqp;
  s.push_back({"nlopt SLSQP", BackendKind::kNlopt, o});
  o.nlopt.algorithm = NloptOptions::Algorithm::kAuglagLbfgs;
  o.nlopt.ftol_rel = o.nlopt.inner_ftol_rel = 1e-10;
  o.max_iterations = 20000;
  s.push_back({"nlopt AUGLAG(L-BFGS)", BackendKind::kNlopt, o});
  o = SolverOptions{};
  o.nlopt.algorithm = NloptOptions::Algorithm::kMma;
  s.push_back({"nlopt MMA", BackendKind::kNlopt, o});
  o = SolverOptions{};
  s.push_back({"ceres (penalties for constraints)", BackendKind::kCeres, o});
  return s;
}

void Describe(int repeats, int slow_repeats) {
  utsname u{};
  uname(&u);
  std::string cpu = "unknown";
  std::ifstream info("/proc/cpuinfo");
  for (std::string line; std::getline(info, line);) {
    if (line.rfind("model name", 0) == 0) {
      cpu = line.substr(line.find(':') + 2);
      break;
    }
  }
  double load[3] = {0, 0, 0};
  std::ifstream la("/proc/loadavg");
  la >> load[0] >> load[1] >> load[2];
  char when[64];
  const std::time_t now = std::time(nullptr);
  std::strftime(when, sizeof(when), "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&now));
  std::printf("# bench_solvers  %s\n# host %s (%s %s), cpu %s, load %.2f %.2f %.2f\n", when, u.nodename, u.sysname,
              u.release, cpu.c_str(), load[0], load[1], load[2]);
  std::printf("# backends:");
  for (const BackendBuildInfo& b : BuiltBackends()) std::printf(" %s=%s", b.name.c_str(), b.built ? "on" : "off");
  std::printf("  (Ipopt 3.11.9 + MUMPS 5.5.1 seq, Ceres 2.1, NLopt 2.7.1 from Debian)\n");
  std::printf("# repeats %d (fast cases), %d (slow cases); times in ms, wall clock of Solver::Solve; "
              "per_prob = total_med / problems in the NLP\n", repeats, slow_repeats);
}

void BenchBackends(const examples::Example& e, const char* title, int repeats, int slow_repeats,
                   const examples::Example* shooting) {
  Header(title);
  for (const Setting& s : Settings()) {
    std::unique_ptr<Solver> solver = MakeSolver(s.kind);
    const bool slow = (s.kind == BackendKind::kNlopt || s.options.ipopt.hessian == IpoptOptions::Hessian::kLimitedMemory) &&
                      e.problem.num_variables() > 50;
    const examples::Example& used = (s.kind == BackendKind::kCeres && shooting != nullptr) ? *shooting : e;
    (void)solver->Solve(used.problem, s.options);  // warm-up (page faults, first-touch)
    Measure(used.name, s.label, *solver, used.problem, s.options, slow ? slow_repeats : repeats);
  }
}

// Ipopt's fixed cost: the same HS071 solve with the parts switched on and off, and the time inside our callbacks.
void BenchIpoptFixedCost(int repeats) {
  Header("Ipopt fixed per-solve cost on HS071 (4 variables, 2 constraints)");
  const examples::Example e = examples::Hs071();
  struct Variant {
    std::string label;
    SolverOptions options;
  };
  std::vector<Variant> variants;
  SolverOptions base;
  base.ipopt.hessian = IpoptOptions::Hessian::kExact;
  base.ipopt.reuse_application = false;
  variants.push_back({"new application (default)", base});
  SolverOptions o = base;
  o.ipopt.reuse_application = true;
  variants.push_back({"reused application", o});
  o = base;
  o.ipopt.print_timing_statistics = true;
  variants.push_back({"new app, print_timing_statistics", o});
  o = base;
  o.ipopt.mu_strategy = "adaptive";
  variants.push_back({"new app, mu_strategy adaptive", o});
  o = base;
  o.ipopt.integer_options.push_back({"mumps_mem_percent", 5});
  variants.push_back({"new app, mumps_mem_percent 5", o});
  o = base;
  o.ipopt.integer_options.push_back({"mumps_pivot_order", 0});
  variants.push_back({"new app, mumps_pivot_order 0 (AMD)", o});
  o = base;
  o.ipopt.hessian = IpoptOptions::Hessian::kLimitedMemory;
  variants.push_back({"new app, L-BFGS Hessian", o});
  o = base;
  o.ipopt.reuse_application = true;
  o.ipopt.integer_options.push_back({"min_refinement_steps", 0});
  variants.push_back({"reused app, min_refinement_steps 0", o});
  for (const Variant& v : variants) {
    std::unique_ptr<Solver> solver = MakeSolver(BackendKind::kIpopt);
    (void)solver->Solve(e.problem, v.options);
    std::vector<Result> results;
    Row row = Measure(e.name, v.label, *solver, e.problem, v.options, repeats, 1, &results);
    // Where the time goes, medians over the repeats.
    std::vector<double> init, optimize, callbacks, internal, per_iter;
    for (const Result& r : results) {
      if (const auto* d = std::get_if<IpoptDetails>(&r.details)) {
        init.push_back(1e3 * d->initialize_seconds);
        optimize.push_back(1e3 * d->optimize_seconds);
        callbacks.push_back(1e3 * d->callback_seconds);
        internal.push_back(1e3 * (d->optimize_seconds - d->callback_seconds));
        per_iter.push_back(1e3 * (d->optimize_seconds - d->callback_seconds) / std::max(1, r.iterations));
      }
    }
    std::printf("%-22s   -> application create+Initialize %.3f, OptimizeTNLP %.3f (our callbacks %.3f, Ipopt+MUMPS "
                "%.3f = %.3f per iteration) ms, medians\n",
                "", Summarise(init).median, Summarise(optimize).median, Summarise(callbacks).median,
                Summarise(internal).median, Summarise(per_iter).median);
  }
}

// Batching: K independent problems stacked into one block-diagonal NLP, one Ipopt call.
void BenchBatching(int repeats, int slow_repeats) {
  Header("Amortising Ipopt: K problems stacked into one block-diagonal NLP (reused application, exact Hessian)");
  SolverOptions o;
  o.ipopt.hessian = IpoptOptions::Hessian::kExact;
  for (const bool bicycle : {false, true}) {
    const examples::Example one = bicycle ? examples::BicycleCollocation(40) : examples::Hs071();
    const std::vector<int> sizes = bicycle ? std::vector<int>{1, 4, 16} : std::vector<int>{1, 10, 50, 200};
    double single_ms = 0.0, single_cost = 0.0;
    for (int k : sizes) {
      Problem stacked;
      for (int i = 0; i < k; ++i) stacked.Append(one.problem, "p" + std::to_string(i) + ".");
      std::unique_ptr<Solver> solver = MakeSolver(BackendKind::kIpopt);
      (void)solver->Solve(stacked, o);
      Row row = Measure(one.name + " x" + std::to_string(k), "ipopt, one NLP", *solver, stacked, o,
                        (bicycle && k > 4) || k > 50 ? slow_repeats : repeats, k);
      if (k == 1) {
        single_ms = row.per_problem_ms;
        single_cost = row.cost;
      }
      std::printf("%-22s   -> cost per problem %.9g (K=1: %.9g), per-problem time / K=1: %.3f\n", "", row.cost / k,
                  single_cost, single_ms > 0 ? row.per_problem_ms / single_ms : 0.0);
    }
    // The same K problems one after another on one reused solver, for comparison.
    const int k = sizes.back();
    std::unique_ptr<Solver> solver = MakeSolver(BackendKind::kIpopt);
    (void)solver->Solve(one.problem, o);
    const Clock::time_point t0 = Clock::now();
    for (int i = 0; i < k; ++i) (void)solver->Solve(one.problem, o);
    const double ms = 1e3 * std::chrono::duration<double>(Clock::now() - t0).count();
    std::printf("%-22s   -> the same %d problems solved one by one (reused application): %.3f ms, %.3f per "
                "problem\n", (one.name + " x" + std::to_string(k)).c_str(), k, ms, ms / k);
  }
}

}  // namespace

int main(int argc, char** argv) {
  int repeats = 50, slow_repeats = 5;
  std::string only;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--repeats") && i + 1 < argc) {
      repeats = std::max(1, std::atoi(argv[++i]));
    } else if (!std::strcmp(argv[i], "--slow-repeats") && i + 1 < argc) {
      slow_repeats = std::max(1, std::atoi(argv[++i]));
    } else if (!std::strcmp(argv[i], "--only") && i + 1 < argc) {
      only = argv[++i];
    } else {
      std::fprintf(stderr, "usage: bench_solvers [--repeats N] [--slow-repeats M] [--only hs071|bicycle|ipopt|batch]\n");
      return 2;
    }
  }
  Describe(repeats, slow_repeats);
  if (only.empty() || only == "hs071") {
    const examples::Example hs071 = examples::Hs071();
    BenchBackends(hs071, "HS071 on every backend", repeats, slow_repeats, nullptr);
  }
  if (only.empty() || only == "bicycle") {
    const examples::Example col = examples::BicycleCollocation(40);
    const examples::Example shoot = examples::BicycleShooting();
    BenchBackends(col, "40-step kinematic bicycle: collocation (Ipopt, NLopt), single shooting (Ceres)", repeats,
                  slow_repeats, &shoot);
  }
  if (only.empty() || only == "ipopt") BenchIpoptFixedCost(repeats);
  if (only.empty() || only == "batch") BenchBatching(repeats, slow_repeats);
  return 0;
}
