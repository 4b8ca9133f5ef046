// mumps_call_timer: an LD_PRELOAD shim that times every dmumps_c call by job and every getrusage call (Ipopt's
// timing statistics), and prints the totals at exit. It is how the Ipopt fixed per-solve cost was located:
//   LD_PRELOAD=build/benchmarks/libmumps_call_timer.so build/benchmarks/bench_solvers --only ipopt
// C++ because the project is CXX-only; the wrapped functions keep their C names and never throw.
#include <dlfcn.h>
#include <dmumps_c.h>
#include <sys/resource.h>
#include <sys/times.h>

#include <cstdio>
#include <cstdlib>
#include <ctime>

extern "C" {
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec); }
static double mumps_t[8]; static long mumps_n[8];
static double rus_t; static long rus_n; static double times_t; static long times_n;
static void report(void) {
  const char* names[8] = {"init(-1)", "end(-2)", "analyse(1)", "factor(2)", "solve(3)", "other", "", ""};
  for (int i = 0; i < 6; ++i) if (mumps_n[i]) fprintf(stderr, "shim: dmumps_c %-11s calls %6ld  total %8.3f ms  mean %7.1f us\n", names[i], mumps_n[i], 1e3 * mumps_t[i], 1e6 * mumps_t[i] / static_cast<double>(mumps_n[i]));
  fprintf(stderr, "shim: getrusage calls %ld total %.3f ms mean %.2f us\n", rus_n, 1e3 * rus_t, rus_n ? 1e6 * rus_t / static_cast<double>(rus_n) : 0);
  fprintf(stderr, "shim: times calls %ld total %.3f ms\n", times_n, 1e3 * times_t);
}
void dmumps_c(DMUMPS_STRUC_C* id) {
  static void (*real)(DMUMPS_STRUC_C*) = nullptr;
  if (!real) { real = reinterpret_cast<void (*)(DMUMPS_STRUC_C*)>(dlsym(RTLD_NEXT, "dmumps_c")); atexit(report); }
  int job = id->job; int k = job == -1 ? 0 : job == -2 ? 1 : job == 1 ? 2 : job == 2 ? 3 : job == 3 ? 4 : 5;
  double t0 = now(); real(id); mumps_t[k] += now() - t0; mumps_n[k]++;
}
int getrusage(__rusage_who_t who, struct rusage* u) noexcept {
  static int (*real)(int, struct rusage*) = nullptr;
  if (!real) real = reinterpret_cast<int (*)(int, struct rusage*)>(dlsym(RTLD_NEXT, "getrusage"));
  double t0 = now(); int r = real(who, u); rus_t += now() - t0; rus_n++; return r;
}
clock_t times(struct tms* b) noexcept {
  static clock_t (*real)(struct tms*) = nullptr;
  if (!real) real = reinterpret_cast<clock_t (*)(struct tms*)>(dlsym(RTLD_NEXT, "times"));
  double t0 = now(); clock_t r = real(b); times_t += now() - t0; times_n++; return r;
}

}  // extern "C"
