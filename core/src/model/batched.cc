// The batched training evaluation of the Action DiTs (see batched.h for what is batched and why).
#include "batched.h"

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <unsupported/Eigen/SpecialFunctions>
#include <vector>

namespace rewam::model::detail {
namespace {

namespace nn = torch::nn;
using RowMat = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using torch::autograd::AutogradContext;
using torch::autograd::variable_list;

// ---- set attention kernels ----------------------------------------------------------------------------
//
// Plain loops over dense float memory in GCC vectors of 8 floats: along the keys j of a transposed key
// matrix (padded with zero keys to a multiple of 8, whose scores are -1e30 and whose weights are therefore
// exactly 0), and along the dh channels of a head. They are compiled twice, for the baseline target and
// with AVX2 + FMA (chosen at run time); dh is a compile-time constant for the widths 8, 16, 24 and 32
// (other widths use scalar loops over the channels). Results differ between the two builds only by float
// rounding.
struct AttnArgs {
  int64_t B, nq, nk, nkp, d, heads, dh;  // nkp: nk rounded up to a multiple of 8
  const int64_t* sets;                   // key set of each query set, or null (identity)
  const float *q, *k, *v;  // rows of q: q + b * qs0 + i * qs1 (channels contiguous); likewise k, v
  int64_t qs0, qs1, ks0, ks1, vs0, vs1;
  const float* mask;  // [Bk, nkp]: the additive mask, -1e30 on the padding
  float scale;
  const float* kt;      // [Bk, heads, dh, nkp]: transposed keys (forward) or values (backward), zero padded
  float* probs;         // [B, heads, nq, nkp]
  float* out;           // forward: [B, nq, d]
  const float* go;      // backward: dL/dout [B, nq, d]
  float *gq, *gk, *gv;  // backward: [B, nq, d], [Bk, nk, d] (accumulated; zero on entry)
  int64_t Bk;
};

#define REWAM_INLINE inline __attribute__((always_inline))

// A head's dh = 8 C channels as C GCC vectors of 8 floats (loads and stores are unaligned copies): the
// products over the channels of a head then compile to whole-register operations (one AVX register, or two
// SSE registers, per chunk) on values kept in registers. Wider generic vectors are avoided: without a
// register of their width GCC lowers them piecewise.
typedef float F8 __attribute__((vector_size(32)));
typedef float F8u __attribute__((vector_size(32), aligned(4), may_alias));  // an unaligned view of memory
template <int C>
struct Lanes {
  F8 v[C];
  REWAM_INLINE void Zero() {
    for (int c = 0; c < C; ++c) v[c] = F8{};
  }
  REWAM_INLINE void Load(const float* p) {
    for (int c = 0; c < C; ++c) v[c] = reinterpret_cast<const F8u*>(p)[c];
  }
  REWAM_INLINE void Store(float* p) const {
    for (int c = 0; c < C; ++c) reinterpret_cast<F8u*>(p)[c] = v[c];
  }
  REWAM_INLINE void Fma(float s, const Lanes& x) {  // this += s x
    for (int c = 0; c < C; ++c) v[c] += s * x.v[c];
  }
};

REWAM_INLINE F8u* V8(float* p) { return reinterpret_cast<F8u*>(p); }
REWAM_INLINE const F8u* V8(const float* p) { return reinterpret_cast<const F8u*>(p); }

// probs = scale * Q K^T + mask, minus each row's maximum (the exponential follows over the whole buffer).
template <int DH>
REWAM_INLINE void Scores(const AttnArgs& a) {
  const int64_t dh = DH > 0 ? DH : a.dh, nkp = a.nkp, nc = nkp / 8;
  for (int64_t b = 0; b < a.B; ++b) {
    const int64_t c = a.sets ? a.sets[b] : b;
    const F8u* m = V8(a.mask + c * nkp);
    for (int64_t h = 0; h < a.heads; ++h) {
      const float* kt = a.kt + (c * a.heads + h) * dh * nkp;
      for (int64_t i = 0; i < a.nq; ++i) {
        const float* qi = a.q + b * a.qs0 + i * a.qs1 + h * dh;
        float* row = a.probs + ((b * a.heads + h) * a.nq + i) * nkp;
        F8u* r = V8(row);
        for (int64_t jc = 0; jc < nc; ++jc) r[jc] = m[jc];
        for (int64_t e = 0; e < dh; ++e) {
          const float qe = qi[e] * a.scale;
          const F8u* kr = V8(kt + e * nkp);
          for (int64_t jc = 0; jc < nc; ++jc) r[jc] += qe * kr[jc];
        }
        float mx = row[0];
        for (int64_t j = 1; j < nkp; ++j) mx = std::max(mx, row[j]);
        for (int64_t jc = 0; jc < nc; ++jc) r[jc] -= mx;
      }
    }
  }
}

// Normalises the exponentiated rows and forms out = A V.
template <int DH>
REWAM_INLINE void Output(const AttnArgs& a) {
  const int64_t dh = DH > 0 ? DH : a.dh, nk = a.nk, nkp = a.nkp, nc = nkp / 8;
  for (int64_t b = 0; b < a.B; ++b) {
    const int64_t c = a.sets ? a.sets[b] : b;
    for (int64_t h = 0; h < a.heads; ++h)
      for (int64_t i = 0; i < a.nq; ++i) {
        float* row = a.probs + ((b * a.heads + h) * a.nq + i) * nkp;
        F8u* r = V8(row);
        F8 s8 = {};
        for (int64_t jc = 0; jc < nc; ++jc) s8 += r[jc];
        float sum = 0;
        for (int l = 0; l < 8; ++l) sum += s8[l];
        const float inv = 1.0f / sum;
        for (int64_t jc = 0; jc < nc; ++jc) r[jc] *= inv;
        float* o = a.out + (b * a.nq + i) * a.d + h * dh;
        if constexpr (DH > 0) {
          Lanes<DH / 8> acc, vj;
          acc.Zero();
          for (int64_t j = 0; j < nk; ++j) {
            vj.Load(a.v + c * a.vs0 + j * a.vs1 + h * dh);
            acc.Fma(row[j], vj);
          }
          acc.Store(o);
        } else {
          for (int64_t e = 0; e < dh; ++e) o[e] = 0;
          for (int64_t j = 0; j < nk; ++j) {
            const float w = row[j];
            const float* vj = a.v + c * a.vs0 + j * a.vs1 + h * dh;
            for (int64_t e = 0; e < dh; ++e) o[e] += w * vj[e];
          }
        }
      }
  }
}

// dA = dO V^T; dS = A (dA - rowsum(A dA)) scale; dQ = dS K; dK += dS^T Q; dV += A^T dO (kt holds V
// transposed).
template <int DH>
REWAM_INLINE void Backward(const AttnArgs& a) {
  const int64_t dh = DH > 0 ? DH : a.dh, nk = a.nk, nkp = a.nkp, nc = nkp / 8;
  std::vector<float> dsv(static_cast<size_t>(nkp));
  const float* ds = dsv.data();
  F8u* d8 = V8(dsv.data());
  for (int64_t b = 0; b < a.B; ++b) {
    const int64_t c = a.sets ? a.sets[b] : b;
    for (int64_t h = 0; h < a.heads; ++h) {
      const float* vt = a.kt + (c * a.heads + h) * dh * nkp;
      for (int64_t i = 0; i < a.nq; ++i) {
        const float* ai = a.probs + ((b * a.heads + h) * a.nq + i) * nkp;
        const float* goi = a.go + (b * a.nq + i) * a.d + h * dh;
        const float* qi = a.q + b * a.qs0 + i * a.qs1 + h * dh;
        float* gqi = a.gq + (b * a.nq + i) * a.d + h * dh;
        const F8u* a8 = V8(ai);
        for (int64_t jc = 0; jc < nc; ++jc) d8[jc] = F8{};
        for (int64_t e = 0; e < dh; ++e) {
          const float g = goi[e];
          const F8u* vr = V8(vt + e * nkp);
          for (int64_t jc = 0; jc < nc; ++jc) d8[jc] += g * vr[jc];
        }
        F8 dot8 = {};
        for (int64_t jc = 0; jc < nc; ++jc) dot8 += d8[jc] * a8[jc];
        float dot = 0;
        for (int l = 0; l < 8; ++l) dot += dot8[l];
        for (int64_t jc = 0; jc < nc; ++jc) d8[jc] = a8[jc] * (d8[jc] - dot) * a.scale;
        if constexpr (DH > 0) {
          Lanes<DH / 8> gq, qv, gov, kj, gkj, gvj;
          gq.Zero();
          qv.Load(qi);
          gov.Load(goi);
          for (int64_t j = 0; j < nk; ++j) {
            const float sj = ds[j], aj = ai[j];
            float* pgk = a.gk + (c * nk + j) * a.d + h * dh;
            float* pgv = a.gv + (c * nk + j) * a.d + h * dh;
            kj.Load(a.k + c * a.ks0 + j * a.ks1 + h * dh);
            gkj.Load(pgk);
            gvj.Load(pgv);
            gq.Fma(sj, kj);
            gkj.Fma(sj, qv);
            gvj.Fma(aj, gov);
            gkj.Store(pgk);
            gvj.Store(pgv);
          }
          gq.Store(gqi);
        } else {
          for (int64_t e = 0; e < dh; ++e) gqi[e] = 0;
          for (int64_t j = 0; j < nk; ++j) {
            const float sj = ds[j], aj = ai[j];
            const float* kj = a.k + c * a.ks0 + j * a.ks1 + h * dh;
            float* gkj = a.gk + (c * nk + j) * a.d + h * dh;
            float* gvj = a.gv + (c * nk + j) * a.d + h * dh;
            for (int64_t e = 0; e < dh; ++e) {
              gqi[e] += sj * kj[e];
              gkj[e] += sj * qi[e];
              gvj[e] += aj * goi[e];
            }
          }
        }
      }
    }
  }
}

template <int DH>
REWAM_INLINE void RunKernel(int which, const AttnArgs& a) {
  if (which == 0)
    Scores<DH>(a);
  else if (which == 1)
    Output<DH>(a);
  else
    Backward<DH>(a);
}

REWAM_INLINE void Dispatch(int which, const AttnArgs& a) {
  switch (a.dh) {
    case 8:
      return RunKernel<8>(which, a);
    case 16:
      return RunKernel<16>(which, a);
    case 24:
      return RunKernel<24>(which, a);
    case 32:
      return RunKernel<32>(which, a);
    default:
      return RunKernel<0>(which, a);
  }
}

__attribute__((target("avx2,fma"))) void DispatchAvx2(int which, const AttnArgs& a) { Dispatch(which, a); }
void DispatchBaseline(int which, const AttnArgs& a) { Dispatch(which, a); }

// which: 0 scores, 1 output, 2 backward.
void Run(int which, const AttnArgs& a) {
  static const bool avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  if (avx2)
    DispatchAvx2(which, a);
  else
    DispatchBaseline(which, a);
}

// softmax(scale * Q K^T + mask) V per (set, head); probabilities are kept for the backward pass.
struct SetAttentionFn : torch::autograd::Function<SetAttentionFn> {
  static AttnArgs Args(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                       const torch::Tensor& ks, int64_t heads, double scale) {
    AttnArgs a{};
    a.B = q.size(0), a.nq = q.size(1), a.d = q.size(2), a.nk = k.size(1), a.heads = heads, a.dh = a.d / heads;
    a.nkp = (a.nk + 7) / 8 * 8;
    a.Bk = k.size(0);
    a.sets = ks.numel() ? ks.data_ptr<int64_t>() : nullptr;
    a.q = q.data_ptr<float>(), a.k = k.data_ptr<float>(), a.v = v.data_ptr<float>();
    a.qs0 = q.stride(0), a.qs1 = q.stride(1), a.ks0 = k.stride(0), a.ks1 = k.stride(1);
    a.vs0 = v.stride(0), a.vs1 = v.stride(1);
    a.scale = static_cast<float>(scale);
    return a;
  }

  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& q, const torch::Tensor& k,
                               const torch::Tensor& v, const torch::Tensor& key_set,
                               const torch::Tensor& mask, int64_t heads, double scale) {
    TORCH_CHECK(q.dim() == 3 && k.dim() == 3 && v.dim() == 3 && q.stride(2) == 1 && k.stride(2) == 1 &&
                    v.stride(2) == 1 && k.sizes() == v.sizes() && q.size(2) == k.size(2) &&
                    q.size(2) % heads == 0,
                "SetAttention: shapes");
    TORCH_CHECK(q.scalar_type() == torch::kFloat && k.scalar_type() == torch::kFloat &&
                    v.scalar_type() == torch::kFloat,
                "SetAttention: float32");
    const int64_t B = q.size(0), Bk = k.size(0), nk = k.size(1);
    TORCH_CHECK(key_set.numel() == 0 ? Bk == B : key_set.numel() == B, "SetAttention: key sets");
    TORCH_CHECK(mask.numel() == 0 || (mask.is_contiguous() && mask.size(0) == Bk && mask.size(1) == nk),
                "SetAttention: mask");
    const auto ks = key_set.numel() ? key_set.contiguous() : key_set;
    if (ks.numel()) {
      const int64_t lo = ks.min().item<int64_t>(), hi = ks.max().item<int64_t>();
      TORCH_CHECK(lo >= 0 && hi < Bk, "SetAttention: key set out of range");
    }
    AttnArgs a = Args(q, k, v, ks, heads, scale);
    auto kt = torch::zeros({Bk, heads, a.dh, a.nkp}, torch::kFloat);
    kt.narrow(3, 0, nk).copy_(k.view({Bk, nk, heads, a.dh}).permute({0, 2, 3, 1}));
    auto mp = torch::full({Bk, a.nkp}, -1e30f, torch::kFloat);
    if (mask.numel())
      mp.narrow(1, 0, nk).copy_(mask);
    else
      mp.narrow(1, 0, nk).zero_();
    auto probs = torch::empty({B, heads, a.nq, a.nkp}, torch::kFloat);
    auto out = torch::empty({B, a.nq, a.d}, torch::kFloat);
    a.mask = mp.data_ptr<float>();
    a.kt = kt.data_ptr<float>(), a.probs = probs.data_ptr<float>(), a.out = out.data_ptr<float>();
    Run(0, a);
    probs.exp_();  // libtorch's vectorised exponential over the whole buffer
    Run(1, a);
    ctx->save_for_backward({q, k, v, ks, probs});
    ctx->saved_data["heads"] = heads;
    ctx->saved_data["scale"] = scale;
    return out;
  }

  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const auto &q = saved[0], &k = saved[1], &v = saved[2], &ks = saved[3], &probs = saved[4];
    const auto go = grads[0].contiguous();
    AttnArgs a = Args(q, k, v, ks, ctx->saved_data["heads"].toInt(), ctx->saved_data["scale"].toDouble());
    auto vt = torch::zeros({a.Bk, a.heads, a.dh, a.nkp}, torch::kFloat);
    vt.narrow(3, 0, a.nk).copy_(v.view({a.Bk, a.nk, a.heads, a.dh}).permute({0, 2, 3, 1}));
    auto gq = torch::empty({a.B, a.nq, a.d}, torch::kFloat);
    auto gk = torch::zeros({a.Bk, a.nk, a.d}, torch::kFloat),
         gv = torch::zeros({a.Bk, a.nk, a.d}, torch::kFloat);
    a.kt = vt.data_ptr<float>(), a.probs = const_cast<float*>(probs.data_ptr<float>());
    a.go = go.data_ptr<float>(), a.gq = gq.data_ptr<float>(), a.gk = gk.data_ptr<float>(),
    a.gv = gv.data_ptr<float>();
    Run(2, a);
    return {gq, gk, gv, torch::Tensor(), torch::Tensor(), torch::Tensor(), torch::Tensor()};
  }
};

// y[:E] = x[:E] We^T + be, y[E:] = x[E:] Wo^T + bo.
struct RoleLinearFn : torch::autograd::Function<RoleLinearFn> {
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& x, int64_t ego_rows,
                               const torch::Tensor& we, const torch::Tensor& be, const torch::Tensor& wo,
                               const torch::Tensor& bo) {
    TORCH_CHECK(x.dim() == 2 && ego_rows >= 0 && ego_rows <= x.size(0), "RoleLinear: shapes");
    const int64_t R = x.size(0), E = ego_rows;
    auto y = torch::empty({R, we.size(0)}, torch::kFloat);
    if (E > 0) {
      auto ye = y.narrow(0, 0, E);
      torch::addmm_out(ye, be, x.narrow(0, 0, E), we.t());
    }
    if (R > E) {
      auto yo = y.narrow(0, E, R - E);
      torch::addmm_out(yo, bo, x.narrow(0, E, R - E), wo.t());
    }
    ctx->save_for_backward({x, we, wo});
    ctx->saved_data["ego"] = ego_rows;
    return y;
  }

  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const auto &x = saved[0], &we = saved[1], &wo = saved[2];
    const int64_t E = ctx->saved_data["ego"].toInt(), R = x.size(0);
    const auto gy = grads[0].contiguous();
    const auto ge = gy.narrow(0, 0, E), gother = gy.narrow(0, E, R - E);
    const auto xe = x.narrow(0, 0, E), xo = x.narrow(0, E, R - E);
    torch::Tensor gx;
    if (ctx->needs_input_grad(0)) {
      gx = torch::empty(x.sizes(), torch::kFloat);
      auto gxe = gx.narrow(0, 0, E), gxo = gx.narrow(0, E, R - E);
      torch::mm_out(gxe, ge, we);
      torch::mm_out(gxo, gother, wo);
    }
    return {gx, torch::Tensor(), ge.t().mm(xe), ge.sum(0), gother.t().mm(xo), gother.sum(0)};
  }
};

// Exact GELU, x Phi(x) = 0.5 x (1 + erf(x / sqrt 2)), with Eigen's vectorised erf and exp; backward
// g (Phi(x) + x phi(x)), phi(x) = exp(-x^2 / 2) / sqrt(2 pi).
struct GeluFn : torch::autograd::Function<GeluFn> {
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& x) {
    const auto xc = x.contiguous();
    auto cdf = torch::empty_like(xc), y = torch::empty_like(xc);
    const Eigen::Map<const Eigen::ArrayXf> a(xc.data_ptr<float>(), xc.numel());
    Eigen::Map<Eigen::ArrayXf> c(cdf.data_ptr<float>(), xc.numel()), o(y.data_ptr<float>(), xc.numel());
    c = 0.5f * (1.0f + (a * static_cast<float>(M_SQRT1_2)).erf());
    o = a * c;
    ctx->save_for_backward({xc, cdf});
    return y;
  }
  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const auto g = grads[0].contiguous();
    auto gx = torch::empty_like(saved[0]);
    const int64_t n = gx.numel();
    const Eigen::Map<const Eigen::ArrayXf> a(saved[0].data_ptr<float>(), n), c(saved[1].data_ptr<float>(), n),
        ga(g.data_ptr<float>(), n);
    Eigen::Map<Eigen::ArrayXf> o(gx.data_ptr<float>(), n);
    const float inv_sqrt_2pi = 0.39894228040143267794f;
    o = ga * (c + a * (a.square() * -0.5f).exp() * inv_sqrt_2pi);
    return {gx};
  }
};

// adaLN: y = LayerNorm(h) (1 + scale) + shift (no affine, eps 1e-6) for h [G, n, d] contiguous and per-group
// modulations scale, shift [G, 1, d]; backward with xhat = (h - mean) rstd and g' = g (1 + scale):
//   dh = rstd (g' - mean(g') - xhat mean(g' xhat)),  dscale = sum_rows g xhat,  dshift = sum_rows g.
struct NormModulateFn : torch::autograd::Function<NormModulateFn> {
  static torch::Tensor forward(AutogradContext* ctx, const torch::Tensor& h, const torch::Tensor& shift,
                               const torch::Tensor& scale) {
    const auto x = h.contiguous(), sh = shift.contiguous(), sc = scale.contiguous();
    const int64_t G = x.size(0), n = x.size(1), d = x.size(2);
    TORCH_CHECK(sh.numel() == G * d && sc.numel() == G * d, "NormModulate: shapes");
    auto y = torch::empty_like(x), xhat = torch::empty_like(x), rstd = torch::empty({G * n}, torch::kFloat);
    const Eigen::Map<const RowMat> X(x.data_ptr<float>(), G * n, d);
    Eigen::Map<RowMat> Y(y.data_ptr<float>(), G * n, d), XH(xhat.data_ptr<float>(), G * n, d);
    float* pr = rstd.data_ptr<float>();
    for (int64_t g = 0; g < G; ++g) {
      const Eigen::Map<const Eigen::RowVectorXf> b(sh.data_ptr<float>() + g * d, d),
          s(sc.data_ptr<float>() + g * d, d);
      const Eigen::RowVectorXf s1 = s.array() + 1.0f;
      for (int64_t r = g * n; r < (g + 1) * n; ++r) {
        const float mean = X.row(r).mean();
        XH.row(r).array() = X.row(r).array() - mean;
        const float rs = 1.0f / std::sqrt(XH.row(r).squaredNorm() / static_cast<float>(d) + 1e-6f);
        XH.row(r) *= rs;
        pr[r] = rs;
        Y.row(r).array() = XH.row(r).array() * s1.array() + b.array();
      }
    }
    ctx->save_for_backward({xhat, rstd, sc});
    return y.view(h.sizes());
  }
  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const auto &xhat = saved[0], &rstd = saved[1], &sc = saved[2];
    const auto go = grads[0].contiguous();
    const int64_t G = xhat.size(0), n = xhat.size(1), d = xhat.size(2);
    auto gh = torch::empty_like(xhat), gshift = torch::empty({G, 1, d}, torch::kFloat),
         gscale = torch::empty({G, 1, d}, torch::kFloat);
    const Eigen::Map<const RowMat> XH(xhat.data_ptr<float>(), G * n, d), GO(go.data_ptr<float>(), G * n, d);
    Eigen::Map<RowMat> GH(gh.data_ptr<float>(), G * n, d);
    const float* pr = rstd.data_ptr<float>();
    Eigen::RowVectorXf gp(d);
    for (int64_t g = 0; g < G; ++g) {
      const Eigen::Map<const Eigen::RowVectorXf> s(sc.data_ptr<float>() + g * d, d);
      Eigen::Map<Eigen::RowVectorXf> gb(gshift.data_ptr<float>() + g * d, d),
          gs(gscale.data_ptr<float>() + g * d, d);
      gb.setZero();
      gs.setZero();
      for (int64_t r = g * n; r < (g + 1) * n; ++r) {
        gb += GO.row(r);
        gs.array() += GO.row(r).array() * XH.row(r).array();
        gp.array() = GO.row(r).array() * (s.array() + 1.0f);
        const float m1 = gp.mean(), m2 = gp.dot(XH.row(r)) / static_cast<float>(d);
        GH.row(r).array() = pr[r] * (gp.array() - m1 - XH.row(r).array() * m2);
      }
    }
    return {gh, gshift, gscale};
  }
};

TrainDits::Role Of(const nn::LinearImpl& e, const nn::LinearImpl& o) {
  return {e.weight, e.bias, o.weight, o.bias};
}
TrainDits::Role Of(nn::Sequential& e, nn::Sequential& o, size_t i) {
  return Of(*e->ptr(i)->as<nn::LinearImpl>(), *o->ptr(i)->as<nn::LinearImpl>());
}
// Layers stacked along the output dimension (fused projections).
TrainDits::Role Stack(const std::vector<TrainDits::Role>& parts) {
  std::vector<torch::Tensor> we, be, wo, bo;
  for (const auto& p : parts) we.push_back(p.we), be.push_back(p.be), wo.push_back(p.wo), bo.push_back(p.bo);
  return {torch::cat(we), torch::cat(be), torch::cat(wo), torch::cat(bo)};
}

}  // namespace

torch::Tensor SetAttention(const torch::Tensor& q, const torch::Tensor& k, const torch::Tensor& v,
                           const torch::Tensor& key_set, const torch::Tensor& mask, int64_t heads,
                           double scale) {
  return SetAttentionFn::apply(q, k, v, key_set, mask, heads, scale);
}

torch::Tensor RoleLinear(const torch::Tensor& x, int64_t ego_rows, const torch::Tensor& w_ego,
                         const torch::Tensor& b_ego, const torch::Tensor& w_other,
                         const torch::Tensor& b_other) {
  return RoleLinearFn::apply(x, ego_rows, w_ego, b_ego, w_other, b_other);
}

TrainDits::TrainDits(NetImpl& net, const torch::Tensor& tokens, const torch::Tensor& valid,
                     const torch::Tensor& state) {
  const ModelConfig& c = net.config;
  S_ = tokens.size(0);
  P_ = c.NumParticipants();
  T_ = kFutureSteps;
  d_ = c.d_model;
  heads_ = c.heads;
  scale_ = 1.0 / std::sqrt(static_cast<double>(d_ / heads_));
  ActionDitImpl &e = *net.ego, &o = *net.other;
  const int64_t L = tokens.size(1);
  // Both DiTs' world keys and values: rows [0, S L) through the ego's projections, the copy after it the
  // others'.
  const auto tok2 = torch::cat({tokens, tokens}).reshape({2 * S_ * L, d_});
  for (size_t b = 0; b < e.blocks->size(); ++b) {
    auto &be = *e.blocks->ptr(b)->as<DitBlockImpl>(), &bo = *o.blocks->ptr(b)->as<DitBlockImpl>();
    qkv_.push_back(Stack({Of(*be.self_attn->q, *bo.self_attn->q), Of(*be.self_attn->k, *bo.self_attn->k),
                          Of(*be.self_attn->v, *bo.self_attn->v)}));
    self_o_.push_back(Of(*be.self_attn->o, *bo.self_attn->o));
    world_q_.push_back(Of(*be.world_attn->q, *bo.world_attn->q));
    world_o_.push_back(Of(*be.world_attn->o, *bo.world_attn->o));
    agent_q_.push_back(Of(*be.agent_attn->q, *bo.agent_attn->q));
    agent_kv_.push_back(
        Stack({Of(*be.agent_attn->k, *bo.agent_attn->k), Of(*be.agent_attn->v, *bo.agent_attn->v)}));
    agent_o_.push_back(Of(*be.agent_attn->o, *bo.agent_attn->o));
    ffn1_.push_back(Of(be.ffn, bo.ffn, 0));
    ffn2_.push_back(Of(be.ffn, bo.ffn, 2));
    ada_.push_back(Of(*be.ada, *bo.ada));
    const auto kv =
        Lin(tok2, S_ * L,
            Stack({Of(*be.world_attn->k, *bo.world_attn->k), Of(*be.world_attn->v, *bo.world_attn->v)}))
            .view({2 * S_, L, 2 * d_});
    world_k_.push_back(kv.narrow(2, 0, d_));
    world_v_.push_back(kv.narrow(2, d_, d_));
  }
  in_ = Of(*e.in, *o.in);
  ego_dit_ = &e;
  other_dit_ = &o;
  time1_ = Of(e.time_mlp, o.time_mlp, 0);
  time2_ = Of(e.time_mlp, o.time_mlp, 2);
  final_ada_ = Of(*e.final_ada, *o.final_ada);
  out_ = Of(*e.out, *o.out);
  pos_ = torch::cat({e.pos.unsqueeze(0), o.pos.unsqueeze(0).expand({P_ - 1, T_, d_})}).unsqueeze(1);
  const auto sm1 = Of(e.state_mlp, o.state_mlp, 0), sm2 = Of(e.state_mlp, o.state_mlp, 2);
  const auto st = state.transpose(0, 1).reshape({P_ * S_, kStateDim});
  state_emb_ = Lin(torch::silu(Lin(st, S_, sm1)), S_, sm2);
  const auto m =
      torch::where(valid, torch::zeros({}, torch::kFloat), torch::full({}, kMaskedLogit, torch::kFloat));
  world_mask_ = torch::cat({m, m}).contiguous();
  const auto sets = torch::arange(P_ * S_, torch::kLong);
  world_set_ = torch::where(sets < S_, sets, S_ + sets.remainder(S_));
}

TrainDits::Level TrainDits::PrepareLevel(const Strategy& s) const {
  const int64_t B = P_ * S_;
  const auto z = s.z.transpose(0, 1).reshape({B * P_, d_});  // rows (query i, scene, key j)
  Level out;
  for (const Role& w : agent_kv_) {
    const auto kv = Lin(z, S_ * P_, w).view({B, P_, 2 * d_});
    out.k.push_back(kv.narrow(2, 0, d_));
    out.v.push_back(kv.narrow(2, d_, d_));
  }
  out.mask = s.mask_add.view({S_, P_, P_}).transpose(0, 1).reshape({B, P_}).contiguous();
  out.any = s.any.view({S_, P_}).t().reshape({P_, S_, 1, 1});
  if (ego_dit_->level_emb.defined())
    out.offset = torch::cat({ego_dit_->LevelOffset(s.level).expand({S_, d_}),
                             other_dit_->LevelOffset(s.level).expand({(P_ - 1) * S_, d_})});
  return out;
}

torch::Tensor TrainDits::Velocity(const torch::Tensor& x, const torch::Tensor& r, const Level* level) const {
  const int64_t R = P_ * S_ * T_, E = S_ * T_, B = P_ * S_;
  const std::vector<int64_t> shape{P_, S_, T_, d_};
  const auto empty = torch::empty({0}, torch::kLong);
  auto h = (Lin(x.transpose(0, 1).reshape({R, kActionDim}), E, in_).view(shape) + pos_);
  const auto tf = TimeFeatures(r.t().reshape({B}));
  auto pre = Lin(torch::silu(Lin(tf, S_, time1_)), S_, time2_) + state_emb_;
  if (level && level->offset.defined()) pre = pre + level->offset;
  const auto cond = torch::silu(pre);
  for (size_t b = 0; b < qkv_.size(); ++b) {
    const auto m = Lin(cond, S_, ada_[b]).view({P_, S_, 1, 12 * d_}).chunk(12, -1);
    auto mod = [&](const torch::Tensor& t, int i) {
      return NormModulateFn::apply(t.view({B, T_, d_}), m[3 * i].view({B, 1, d_}),
                                   m[3 * i + 1].view({B, 1, d_}))
          .view({R, d_});
    };
    // 1. temporal self-attention.
    const auto qkv = Lin(mod(h, 0), E, qkv_[b]).view({B, T_, 3 * d_});
    auto a = SetAttention(qkv.narrow(2, 0, d_), qkv.narrow(2, d_, d_), qkv.narrow(2, 2 * d_, d_), empty,
                          empty, heads_, scale_);
    h = torch::addcmul(h, m[2], Lin(a.view({R, d_}), E, self_o_[b]).view(shape));
    // 2. cross-attention to the world tokens of the set's scene, with its DiT's keys and values.
    a = SetAttention(Lin(mod(h, 1), E, world_q_[b]).view({B, T_, d_}), world_k_[b], world_v_[b], world_set_,
                     world_mask_, heads_, scale_);
    h = torch::addcmul(h, m[5], Lin(a.view({R, d_}), E, world_o_[b]).view(shape));
    // 3. masked cross-agent attention; nothing for a participant without a visible key.
    if (level) {
      a = SetAttention(Lin(mod(h, 2), E, agent_q_[b]).view({B, T_, d_}), level->k[b], level->v[b], empty,
                       level->mask, heads_, scale_);
      h = torch::addcmul(h, m[8], Lin(a.view({R, d_}), E, agent_o_[b]).view(shape) * level->any);
    }
    // 4. feed-forward.
    const auto f = GeluFn::apply(Lin(mod(h, 3), E, ffn1_[b]));
    h = torch::addcmul(h, m[11], Lin(f, E, ffn2_[b]).view(shape));
  }
  const auto f = Lin(cond, S_, final_ada_).view({P_, S_, 1, 2 * d_}).chunk(2, -1);
  const auto y =
      NormModulateFn::apply(h.view({B, T_, d_}), f[0].view({B, 1, d_}), f[1].view({B, 1, d_})).view({R, d_});
  return Lin(y, E, out_).view({P_, S_, T_, kActionDim}).transpose(0, 1);
}

torch::Tensor TrainDits::Sample(const torch::Tensor& noise, int steps, Solver solver,
                                const Level* level) const {
  // The same arithmetic as NetImpl::Sample with r_start = 1.
  auto x = noise;
  const double dt = 1.0 / steps;
  const std::vector<int64_t> shape{noise.size(0), noise.size(1)};
  for (int i = 0; i < steps; ++i) {
    const double r = 1.0 - i * dt;
    auto v = Velocity(x, torch::full(shape, r), level);
    if (solver == Solver::kHeun) {
      auto xp = x - dt * v;
      auto v2 = Velocity(xp, torch::full(shape, r - dt), level);
      x = x - dt * 0.5 * (v + v2);
    } else {
      x = x - dt * v;
    }
  }
  return x;
}

std::pair<torch::Tensor, torch::Tensor> TrainWorldTokens(WorldEncoderImpl& w, const Batch& b) {
  const int64_t S = b.Scenes();
  auto lane = std::get<0>(w.lane_point->forward(b.lanes).max(2));
  lane = w.lane_out->forward(lane) + w.kind[0];
  const auto scale = torch::tensor({0.2f, 0.5f});
  const auto agent = w.agent_mlp->forward(torch::cat({b.history, b.type, b.size * scale}, -1)) + w.kind[1];
  const auto cmd = (w.command->forward(b.command) + w.kind[2]).unsqueeze(1);
  auto x = torch::cat({lane, agent, cmd}, 1);  // [S, Lv, d]
  const int64_t L = x.size(1), d = x.size(2);
  const auto valid = torch::cat({b.lane_valid, b.valid, torch::ones({S, 1})}, 1) > 0.5;
  const auto mask =
      torch::where(valid, torch::zeros({}, torch::kFloat), torch::full({}, kMaskedLogit, torch::kFloat))
          .contiguous();
  const auto empty = torch::empty({0}, torch::kLong);
  for (const auto& m : *w.layers) {
    auto& layer = *m->as<EncoderLayerImpl>();
    auto& a = *layer.attn;
    const auto y = layer.ln1->forward(x).reshape({S * L, d});
    const auto qkv = torch::addmm(torch::cat({a.q->bias, a.k->bias, a.v->bias}), y,
                                  torch::cat({a.q->weight, a.k->weight, a.v->weight}).t())
                         .view({S, L, 3 * d});
    const auto att = SetAttention(qkv.narrow(2, 0, d), qkv.narrow(2, d, d), qkv.narrow(2, 2 * d, d), empty,
                                  mask, a.heads_, 1.0 / std::sqrt(static_cast<double>(d / a.heads_)));
    x = x + a.o->forward(att);
    auto& ffn = layer.ffn;
    const auto f = GeluFn::apply(ffn->ptr(0)->as<nn::LinearImpl>()->forward(layer.ln2->forward(x)));
    x = x + ffn->ptr(2)->as<nn::LinearImpl>()->forward(f);
  }
  x = w.final_ln->forward(x) * valid.unsqueeze(-1).to(torch::kFloat);
  return {x, valid};
}

}  // namespace rewam::model::detail
