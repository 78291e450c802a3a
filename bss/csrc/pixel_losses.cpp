// The fused CPU kernels of bss.fused_losses: L_pho (eq. 2) and L_SSIM (eq. 3) of S warps of each target frame,
// and L_sc (eq. 4), each computing a plane's losses and their gradients in one pass over it, in the forward pass
// (bss.losses' torch path is the same equations); the backward pass only scales the gradients. Measured: running
// the kernels again in the backward pass with the incoming gradients, instead of storing gradient maps, was 2x
// slower.
//
// Why by hand: the torch path makes ~40 passes over the full-resolution warps (SSIM's five box filters, their
// padding and layout copies, the masks, forward and backward), and on a 2-core CPU it is bound by that memory
// traffic; here every plane is read once and stays in cache while its 3x3 statistics, losses and gradients are
// computed. Everything is IEEE + - * / in a fixed order (no -march, no contraction), so the result is the same
// on every x86-64 CPU and for every thread count: planes are independent and their sums are added in order.
//
#include <torch/extension.h>

#include <ATen/Parallel.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace {

constexpr double kC1 = 0.01 * 0.01;
constexpr double kC2 = 0.03 * 0.03;

inline int64_t reflect_row(int64_t i, int64_t n) {  // padded index 0..n+1 -> source index
  return i == 0 ? 1 : (i == n + 1 ? n - 2 : i - 1);
}

// dst (H+2) x (W+2) = src (H x W) with one pixel of reflection padding.
template <typename T>
void pad_reflect(const T* src, T* dst, int64_t H, int64_t W) {
  const int64_t Wp = W + 2;
  for (int64_t i = 0; i < H + 2; ++i) {
    const T* row = src + reflect_row(i, H) * W;
    T* out = dst + i * Wp;
    out[0] = row[1];
    for (int64_t j = 0; j < W; ++j) out[j + 1] = row[j];
    out[W + 1] = row[W - 2];
  }
}

// out (H x W) = 3x3 box sums of a padded (H+2) x (W+2) array; rows: scratch of (H+2) x W.
template <typename T>
void box_sum(const T* pad, T* out, T* rows, int64_t H, int64_t W) {
  const int64_t Wp = W + 2;
  for (int64_t i = 0; i < H + 2; ++i) {
    const T* p = pad + i * Wp;
    T* r = rows + i * W;
    for (int64_t j = 0; j < W; ++j) r[j] = p[j] + p[j + 1] + p[j + 2];
  }
  for (int64_t i = 0; i < H; ++i) {
    const T* a = rows + i * W;
    T* o = out + i * W;
    for (int64_t j = 0; j < W; ++j) o[j] = a[j] + a[j + W] + a[j + 2 * W];
  }
}

// The adjoint of box_sum: gpad ((H+2) x (W+2)) = the sum of g (H x W) over the windows that cover each padded
// pixel; cols: scratch of (H+2) x W.
template <typename T>
void box_sum_adjoint(const T* g, T* gpad, T* cols, int64_t H, int64_t W) {
  const int64_t Wp = W + 2;
  for (int64_t i = 0; i < H + 2; ++i) {
    T* c = cols + i * W;
    std::fill(c, c + W, T(0));
    for (int64_t k = std::max<int64_t>(0, i - 2); k <= std::min<int64_t>(H - 1, i); ++k) {
      const T* gr = g + k * W;
      for (int64_t j = 0; j < W; ++j) c[j] += gr[j];
    }
  }
  for (int64_t i = 0; i < H + 2; ++i) {
    const T* c = cols + i * W;
    T* o = gpad + i * Wp;
    o[0] = c[0];
    o[1] = c[0] + c[1];
    for (int64_t j = 2; j < W; ++j) o[j] = c[j - 2] + c[j - 1] + c[j];
    o[W] = c[W - 2] + c[W - 1];
    o[W + 1] = c[W - 1];
  }
}

// dst (H x W) = the gradient of a reflection-padded array folded back onto its source (adjoint of pad_reflect).
template <typename T>
void fold_reflect(const T* gpad, T* dst, int64_t H, int64_t W) {
  const int64_t Wp = W + 2;
  std::fill(dst, dst + H * W, T(0));
  for (int64_t i = 0; i < H + 2; ++i) {
    const T* g = gpad + i * Wp;
    T* row = dst + reflect_row(i, H) * W;
    for (int64_t j = 0; j < W; ++j) row[j] += g[j + 1];
    row[1] += g[0];
    row[W - 2] += g[W + 1];
  }
}

template <typename T>
T sign(T v) {
  return T((v > T(0)) - (v < T(0)));  // 0 at 0, as torch's abs backward
}

// The per-pixel part of L_pho and L_SSIM for one plane of n pixels, from the 3x3 box sums of x, y, x^2, y^2 and xy:
// each loss's term into lp, ls (summed by the caller in order, in double), the weight gradients added into gw_p,
// gw_s, and the gradients in y: gy_p of L_pho, ga, gb, gc of -m SSIM in (mu_y, E[y^2], E[xy]) (the box filter's
// adjoint is applied by the caller). A function of its own so that its arrays are __restrict: no loop-carried sum
// and no possible overlap, so the compiler vectorises the loop without reordering any addition (inline, GCC gave
// up on the alias checks of 16 arrays and ran it scalar).
template <typename T>
void ssim_pixels(int64_t n, const T* __restrict x, const T* __restrict y, const T* __restrict w, T m_scale,
                 const T* __restrict sx, const T* __restrict sy, const T* __restrict sxx, const T* __restrict syy,
                 const T* __restrict sxy, T* __restrict lp, T* __restrict ls, T* __restrict gw_p, T* __restrict gw_s,
                 T* __restrict gy_p, T* __restrict ga, T* __restrict gb, T* __restrict gc) {
  const T c1 = T(kC1), c2 = T(kC2), ninth = T(1) / T(9);
  for (int64_t k = 0; k < n; ++k) {
    const T mx = sx[k] * ninth, my = sy[k] * ninth;
    const T n1 = T(2) * mx * my + c1;
    const T n2 = T(2) * (sxy[k] * ninth - mx * my) + c2;
    const T d1 = mx * mx + my * my + c1;
    const T d2 = (sxx[k] * ninth - mx * mx) + (syy[k] * ninth - my * my) + c2;
    const T inv_d = T(1) / (d1 * d2);
    const T ssim = n1 * n2 * inv_d;
    const T diff = y[k] - x[k];
    const T m = w[k] * m_scale;
    const T abs_diff = diff < T(0) ? -diff : diff;
    lp[k] = m * abs_diff;
    ls[k] = m * (T(1) - ssim);
    gw_p[k] += abs_diff * m_scale;
    gw_s[k] += (T(1) - ssim) * m_scale;
    gy_p[k] = sign(diff) * m;
    // d(-m SSIM) / d(mu_y, E[y^2], E[xy]) of this window; mu = box_sum / 9 is applied in the caller's adjoint.
    // 1/d1 = d2 inv_d and 1/d2 = d1 inv_d: one division per pixel instead of four.
    ga[k] = -m * (T(2) * mx * (n2 - n1) * inv_d - T(2) * my * ssim * (d2 * inv_d - d1 * inv_d));
    gb[k] = m * ssim * (d1 * inv_d);
    gc[k] = -m * (T(2) * n1 * inv_d);
  }
}

// L_pho and L_SSIM. warped (P, C, S, H, W): S warps of pair p's source; target (P, C, H, W); weight (P, S, H, W)
// = O * V; inv_count (P, S) = 1 / max(|V|, 1); scale = 1 / B. Per pixel, with m = weight * inv_count * scale / C:
//   L_pho = sum m * |y - x|,   L_SSIM = sum m * (1 - SSIM(x, y)),
// SSIM over a 3x3 box window with reflection padding, c1 = 0.01^2, c2 = 0.03^2 (bss.loss_equations.ssim).
// With need_grad, also the gradients of each loss in warped and in weight. One work unit per (pair, scale).
template <typename T>
std::vector<at::Tensor> photometric_ssim_impl(const at::Tensor& warped, const at::Tensor& target,
                                              const at::Tensor& weight, const at::Tensor& inv_count, double scale,
                                              bool need_grad) {
  const int64_t P = warped.size(0), C = warped.size(1), S = warped.size(2), H = warped.size(3), W = warped.size(4);
  const int64_t HW = H * W, HWp = (H + 2) * (W + 2);
  const T* y_all = warped.data_ptr<T>();
  const T* x_all = target.data_ptr<T>();
  const T* w_all = weight.data_ptr<T>();
  const T* ic_all = inv_count.data_ptr<T>();
  at::Tensor pho_y, ssim_y, pho_w, ssim_w;
  if (need_grad) {
    pho_y = at::empty_like(warped), ssim_y = at::empty_like(warped);
    pho_w = at::empty_like(weight), ssim_w = at::empty_like(weight);
  }
  std::vector<double> sums(2 * P * S, 0.0);  // per (pair, scale): L_pho, L_SSIM
  const T ninth = T(1) / T(9);
  // One work unit per pair: the target's padded plane and its box sums are computed once per channel and serve all
  // S warps of it; each (pair, scale)'s sums and weight gradients still add over channels in order.
  at::parallel_for(0, P, 1, [&](int64_t begin, int64_t end) {
    std::vector<T> xp(HWp), yp(HWp), tmp(HWp), rows((H + 2) * W);
    std::vector<T> sx(HW), sy(HW), sxx(HW), syy(HW), sxy(HW), lp(HW), ls(HW), ga(HW), gb(HW), gc(HW);
    std::vector<T> pa(HWp), pb(HWp), pc(HWp), gpad(HWp);
    // without a gradient, the gradient maps go to scratch that nothing reads
    std::vector<T> sink(need_grad ? 0 : 3 * HW);
    std::vector<double> pho(S), dssim(S);
    for (int64_t p = begin; p < end; ++p) {
      std::fill(pho.begin(), pho.end(), 0.0);
      std::fill(dssim.begin(), dssim.end(), 0.0);
      if (need_grad) {
        std::fill(pho_w.data_ptr<T>() + p * S * HW, pho_w.data_ptr<T>() + (p + 1) * S * HW, T(0));
        std::fill(ssim_w.data_ptr<T>() + p * S * HW, ssim_w.data_ptr<T>() + (p + 1) * S * HW, T(0));
      }
      for (int64_t c = 0; c < C; ++c) {
        const T* x = x_all + (p * C + c) * HW;
        pad_reflect(x, xp.data(), H, W);
        box_sum(xp.data(), sx.data(), rows.data(), H, W);
        for (int64_t k = 0; k < HWp; ++k) tmp[k] = xp[k] * xp[k];
        box_sum(tmp.data(), sxx.data(), rows.data(), H, W);
        for (int64_t s = 0; s < S; ++s) {
          const int64_t unit = p * S + s;
          const T* w = w_all + unit * HW;
          const T m_scale = ic_all[unit] * T(scale) / T(C);  // m = w * m_scale
          T* gw_p = need_grad ? pho_w.data_ptr<T>() + unit * HW : sink.data();
          T* gw_s = need_grad ? ssim_w.data_ptr<T>() + unit * HW : sink.data() + HW;
          const T* y = y_all + ((p * C + c) * S + s) * HW;
          const int64_t plane = ((p * C + c) * S + s) * HW;
          T* gy_p = need_grad ? pho_y.data_ptr<T>() + plane : sink.data() + 2 * HW;
          pad_reflect(y, yp.data(), H, W);
          box_sum(yp.data(), sy.data(), rows.data(), H, W);
          for (int64_t k = 0; k < HWp; ++k) tmp[k] = yp[k] * yp[k];
          box_sum(tmp.data(), syy.data(), rows.data(), H, W);
          for (int64_t k = 0; k < HWp; ++k) tmp[k] = xp[k] * yp[k];
          box_sum(tmp.data(), sxy.data(), rows.data(), H, W);
          ssim_pixels(HW, x, y, w, m_scale, sx.data(), sy.data(), sxx.data(), syy.data(), sxy.data(), lp.data(),
                      ls.data(), gw_p, gw_s, gy_p, ga.data(), gb.data(), gc.data());
          double plane_pho = pho[s], plane_dssim = dssim[s];  // in registers: pho and dssim may alias
          for (int64_t k = 0; k < HW; ++k) {
            plane_pho += double(lp[k]);
            plane_dssim += double(ls[k]);
          }
          pho[s] = plane_pho, dssim[s] = plane_dssim;
          if (!need_grad) continue;
          box_sum_adjoint(ga.data(), pa.data(), rows.data(), H, W);
          box_sum_adjoint(gb.data(), pb.data(), rows.data(), H, W);
          box_sum_adjoint(gc.data(), pc.data(), rows.data(), H, W);
          for (int64_t k = 0; k < HWp; ++k) gpad[k] = (pa[k] + T(2) * yp[k] * pb[k] + xp[k] * pc[k]) * ninth;
          fold_reflect(gpad.data(), ssim_y.data_ptr<T>() + plane, H, W);
        }
      }
      for (int64_t s = 0; s < S; ++s) {
        sums[2 * (p * S + s)] = pho[s];
        sums[2 * (p * S + s) + 1] = dssim[s];
      }
    }
  });
  double pho = 0.0, dssim = 0.0;
  for (int64_t u = 0; u < P * S; ++u) {
    pho += sums[2 * u];
    dssim += sums[2 * u + 1];
  }
  at::Tensor losses = at::empty({2}, warped.options());
  losses.data_ptr<T>()[0] = T(pho);
  losses.data_ptr<T>()[1] = T(dssim);
  if (!need_grad) return {losses};
  return {losses, pho_y, ssim_y, pho_w, ssim_w};
}

void check_cpu(std::initializer_list<const at::Tensor*> tensors, at::ScalarType dtype) {
  for (const at::Tensor* t : tensors) {
    TORCH_CHECK(t->device().is_cpu() && t->is_contiguous() && t->scalar_type() == dtype,
                "expected contiguous CPU tensors of one dtype");
  }
}

std::vector<at::Tensor> photometric_ssim(const at::Tensor& warped, const at::Tensor& target, const at::Tensor& weight,
                                         const at::Tensor& inv_count, double scale, bool need_grad) {
  TORCH_CHECK(warped.dim() == 5, "warped: expected (P, C, S, H, W), got ", warped.sizes());
  const int64_t P = warped.size(0), C = warped.size(1), S = warped.size(2), H = warped.size(3), W = warped.size(4);
  TORCH_CHECK(H >= 2 && W >= 2, "warped: SSIM's reflection padding needs H, W >= 2, got ", warped.sizes());
  TORCH_CHECK(target.sizes() == at::IntArrayRef({P, C, H, W}), "target: expected (P, C, H, W), got ", target.sizes());
  TORCH_CHECK(weight.sizes() == at::IntArrayRef({P, S, H, W}), "weight: expected (P, S, H, W), got ", weight.sizes());
  TORCH_CHECK(inv_count.sizes() == at::IntArrayRef({P, S}), "inv_count: expected (P, S), got ", inv_count.sizes());
  check_cpu({&warped, &target, &weight, &inv_count}, warped.scalar_type());
  return AT_DISPATCH_FLOATING_TYPES(warped.scalar_type(), "photometric_ssim", [&] {
    return photometric_ssim_impl<scalar_t>(warped, target, weight, inv_count, scale, need_grad);
  });
}

// dst[c * dc + k * dk] = src[c * sc + k * sk] for c < C, k < K, in blocks of 16 k: each block touches one
// cache line per c on the planar side instead of one per element (the strided loop was a fifth of L_sc's time).
template <typename T>
void transpose_blocked(const T* src, T* dst, int64_t C, int64_t K, int64_t sc, int64_t sk, int64_t dc, int64_t dk) {
  constexpr int64_t kBlock = 16;
  for (int64_t k0 = 0; k0 < K; k0 += kBlock) {
    const int64_t k1 = std::min(K, k0 + kBlock);
    for (int64_t c = 0; c < C; ++c) {
      for (int64_t k = k0; k < k1; ++k) dst[c * dc + k * dk] = src[c * sc + k * sk];
    }
  }
}

// Bilinear upsampling from n_in to n_out samples along one axis, as torch's interpolate(mode="bilinear",
// align_corners=False): output i reads inputs i0 and i1 with weights 1 - l and l, at the source coordinate
// (i + 0.5) n_in / n_out - 0.5 clamped at 0.
template <typename T>
struct LinearTaps {
  std::vector<int64_t> i0, i1;
  std::vector<T> l;
  LinearTaps(int64_t n_in, int64_t n_out) : i0(n_out), i1(n_out), l(n_out) {
    const T ratio = n_out > 0 ? T(n_in) / T(n_out) : T(0);
    for (int64_t i = 0; i < n_out; ++i) {
      const T src = std::max(T(0), (T(i) + T(0.5)) * ratio - T(0.5));
      i0[i] = std::min(int64_t(src), n_in - 1);
      i1[i] = std::min(i0[i] + 1, n_in - 1);
      l[i] = src - T(i0[i]);
    }
  }
};

// fn(k, i00, i01, i10, i11, hy, ly, hx, lx) for every output pixel k = i * W + j of an upsampling from (h, w) to
// (H, W) = (ty's, tx's outputs): its four input pixels and their row (hy = 1 - ly, ly) and column weights.
template <typename T, typename Fn>
void for_each_upsampled_pixel(const LinearTaps<T>& ty, const LinearTaps<T>& tx, int64_t w, Fn fn) {
  const int64_t H = int64_t(ty.l.size()), W = int64_t(tx.l.size());
  for (int64_t i = 0; i < H; ++i) {
    const T ly = ty.l[i], hy = T(1) - ly;
    const int64_t r0 = ty.i0[i] * w, r1 = ty.i1[i] * w;
    for (int64_t j = 0; j < W; ++j) {
      const T lx = tx.l[j];
      fn(i * W + j, r0 + tx.i0[j], r0 + tx.i1[j], r1 + tx.i0[j], r1 + tx.i1[j], hy, ly, T(1) - lx, lx);
    }
  }
}

// dst (H*W, Cp) = the C planes src (C, h, w) upsampled bilinearly to (H, W), pixel-major (padding classes untouched).
template <typename T>
void upsample_to_pixel_major(const T* src, T* dst, int64_t C, int64_t h, int64_t w, int64_t Cp,
                             const LinearTaps<T>& ty, const LinearTaps<T>& tx) {
  for_each_upsampled_pixel(ty, tx, w, [&](int64_t k, int64_t i00, int64_t i01, int64_t i10, int64_t i11, T hy, T ly,
                                          T hx, T lx) {
    T* out = dst + k * Cp;
    for (int64_t c = 0; c < C; ++c) {
      const T* plane = src + c * h * w;
      out[c] = hy * (hx * plane[i00] + lx * plane[i01]) + ly * (hx * plane[i10] + lx * plane[i11]);
    }
  });
}

// The adjoint of upsample_to_pixel_major: dst (C, h, w) = the gradient g (H*W, Cp) folded back onto the coarse planes.
template <typename T>
void upsample_adjoint(const T* g, T* dst, int64_t C, int64_t h, int64_t w, int64_t Cp, const LinearTaps<T>& ty,
                      const LinearTaps<T>& tx) {
  std::fill(dst, dst + C * h * w, T(0));
  for_each_upsampled_pixel(ty, tx, w, [&](int64_t k, int64_t i00, int64_t i01, int64_t i10, int64_t i11, T hy, T ly,
                                          T hx, T lx) {
    const T* gk = g + k * Cp;
    for (int64_t c = 0; c < C; ++c) {
      T* plane = dst + c * h * w;
      const T top = hy * gk[c], bottom = ly * gk[c];
      plane[i00] += hx * top;
      plane[i01] += lx * top;
      plane[i10] += hx * bottom;
      plane[i11] += lx * bottom;
    }
  });
}

// L_sc: the sum over the Q directed pairs of each snippet, S' scales and pixels of m * sum_c |P_t'(p')_c - P_t(p)_c|,
// m = weight * inv_count * scale, P_t'(p') sampled bilinearly at pixel p' (grid_sample's align_corners=True, zeros
// outside). probs: S' tensors (B, F, C, h_s, w_s), one per scale, each at (H, W) or smaller (then upsampled
// bilinearly to (H, W) first, align_corners=False, as bss.losses.upsampled); coords (B*Q, S', H, W, 2) pixel (x, y)
// in the source; weight (B*Q, S', H, W); inv_count (B*Q, S'); targets, sources: the pairs' frames. With need_grad,
// also dL_sc / d probs, at each tensor's own size. One work unit per (snippet, scale): its pairs run in order and
// write only its own planes.
//
// A unit's frames go to pixel-major (H*W, C) scratch first (transposed, or upsampled straight into it), so that a
// pixel's C classes at each bilinear corner are contiguous and the loops over classes vectorise; the planar layout
// read C planes and scattered into C more per corner (3.4x slower at 11 classes, one thread). Upsampling here
// instead of in torch saves the full-size copies of the coarse maps and torch's slow upsampling backward.
template <typename T>
std::vector<at::Tensor> semantic_impl(const std::vector<at::Tensor>& probs, const at::Tensor& coords,
                                      const at::Tensor& weight, const at::Tensor& inv_count, double scale,
                                      const std::vector<int64_t>& targets, const std::vector<int64_t>& sources,
                                      bool need_grad) {
  const int64_t S = int64_t(probs.size()), B = probs[0].size(0), F = probs[0].size(1), C = probs[0].size(2),
                H = coords.size(2), W = coords.size(3), Q = int64_t(targets.size()), HW = H * W;
  const T* xy_all = coords.data_ptr<T>();
  const T* w_all = weight.data_ptr<T>();
  const T* ic_all = inv_count.data_ptr<T>();
  std::vector<at::Tensor> grads;
  if (need_grad) {
    for (const at::Tensor& p : probs) grads.push_back(at::empty_like(p));
  }
  std::vector<double> sums(B * S, 0.0);
  at::parallel_for(0, B * S, 1, [&](int64_t begin, int64_t end) {
    // Cp: C rounded up to 4, so that every class loop is whole SIMD vectors; the padding classes stay 0 and
    // contribute nothing (they are left out of the error sum and never copied out)
    const int64_t Cp = (C + 3) / 4 * 4;
    std::vector<T> frames(F * HW * Cp, T(0)), g_frames(need_grad ? F * HW * Cp : 0), diff(Cp);
    T* __restrict d = diff.data();
    for (int64_t unit = begin; unit < end; ++unit) {
      const int64_t b = unit / S, s = unit % S;
      const int64_t h = probs[s].size(3), w = probs[s].size(4), hw = h * w;
      const bool coarse = h != H || w != W;
      const LinearTaps<T> ty(h, coarse ? H : 0), tx(w, coarse ? W : 0);
      const T* planes = probs[s].data_ptr<T>() + b * F * C * hw;  // plane c of frame f at (f * C + c) * hw
      for (int64_t f = 0; f < F; ++f) {
        if (coarse) {
          upsample_to_pixel_major(planes + f * C * hw, frames.data() + f * HW * Cp, C, h, w, Cp, ty, tx);
        } else {
          transpose_blocked(planes + f * C * HW, frames.data() + f * HW * Cp, C, HW, HW, 1, 1, Cp);
        }
      }
      if (need_grad) std::fill(g_frames.begin(), g_frames.end(), T(0));
      double total = 0.0;
      for (int64_t q = 0; q < Q; ++q) {
        const int64_t pair = (b * Q + q) * S + s;  // index of (pair, scale) in coords, weight and inv_count
        const T* xy = xy_all + pair * HW * 2;
        const T* w = w_all + pair * HW;
        const T m_scale = ic_all[pair] * T(scale);
        const T* src = frames.data() + sources[q] * HW * Cp;
        const T* tgt = frames.data() + targets[q] * HW * Cp;
        T* g_src = need_grad ? g_frames.data() + sources[q] * HW * Cp : nullptr;
        T* g_tgt = need_grad ? g_frames.data() + targets[q] * HW * Cp : nullptr;
        for (int64_t k = 0; k < HW; ++k) {
          const T m = w[k] * m_scale;
          if (m == T(0)) continue;  // outside V or O = 0: no contribution and no gradient
          // Bilinear corners and weights; a corner outside the frame gets weight 0 and reads pixel 0 (zeros padding).
          const T x = xy[2 * k], y = xy[2 * k + 1];
          const T fx0 = std::floor(x), fy0 = std::floor(y);
          T w00 = 0, w01 = 0, w10 = 0, w11 = 0;
          int64_t i00 = 0, i01 = 0, i10 = 0, i11 = 0;
          if (fx0 >= T(-1) && fx0 <= T(W - 1) && fy0 >= T(-1) && fy0 <= T(H - 1)) {
            const int64_t x0 = int64_t(fx0), y0 = int64_t(fy0), x1 = x0 + 1, y1 = y0 + 1;
            const T ax = x - fx0, ay = y - fy0;
            const bool l = x0 >= 0, r = x1 <= W - 1, t = y0 >= 0, dn = y1 <= H - 1;
            if (l && t) w00 = (T(1) - ax) * (T(1) - ay), i00 = y0 * W + x0;
            if (r && t) w01 = ax * (T(1) - ay), i01 = y0 * W + x1;
            if (l && dn) w10 = (T(1) - ax) * ay, i10 = y1 * W + x0;
            if (r && dn) w11 = ax * ay, i11 = y1 * W + x1;
          }
          const T* __restrict s00 = src + i00 * Cp;
          const T* __restrict s01 = src + i01 * Cp;
          const T* __restrict s10 = src + i10 * Cp;
          const T* __restrict s11 = src + i11 * Cp;
          const T* __restrict t0 = tgt + k * Cp;
          for (int64_t c = 0; c < Cp; ++c) d[c] = w00 * s00[c] + w01 * s01[c] + w10 * s10[c] + w11 * s11[c] - t0[c];
          T lanes[4] = {0, 0, 0, 0};  // the sum over classes in 4 lanes (padding adds 0), combined in a fixed order
          for (int64_t c = 0; c < Cp; c += 4) {
            for (int64_t l = 0; l < 4; ++l) lanes[l] += d[c + l] < T(0) ? -d[c + l] : d[c + l];
          }
          const T err = (lanes[0] + lanes[1]) + (lanes[2] + lanes[3]);
          total += double(m * err);
          if (!need_grad) continue;
          for (int64_t c = 0; c < Cp; ++c) d[c] = sign(d[c]) * m;
          T* __restrict gt = g_tgt + k * Cp;
          for (int64_t c = 0; c < Cp; ++c) gt[c] -= d[c];
          // one corner at a time: corners that coincide (weight 0 outside the frame) add in the planar order
          T* g00 = g_src + i00 * Cp;
          for (int64_t c = 0; c < Cp; ++c) g00[c] += d[c] * w00;
          T* g01 = g_src + i01 * Cp;
          for (int64_t c = 0; c < Cp; ++c) g01[c] += d[c] * w01;
          T* g10 = g_src + i10 * Cp;
          for (int64_t c = 0; c < Cp; ++c) g10[c] += d[c] * w10;
          T* g11 = g_src + i11 * Cp;
          for (int64_t c = 0; c < Cp; ++c) g11[c] += d[c] * w11;
        }
      }
      sums[unit] = total;
      if (!need_grad) continue;
      T* out = grads[s].data_ptr<T>() + b * F * C * hw;
      for (int64_t f = 0; f < F; ++f) {
        if (coarse) {
          upsample_adjoint(g_frames.data() + f * HW * Cp, out + f * C * hw, C, h, w, Cp, ty, tx);
        } else {
          transpose_blocked(g_frames.data() + f * HW * Cp, out + f * C * HW, C, HW, 1, Cp, HW, 1);
        }
      }
    }
  });
  double total = 0.0;
  for (double v : sums) total += v;
  at::Tensor loss = at::empty({}, coords.options());
  loss.data_ptr<T>()[0] = T(total);
  if (!need_grad) return {loss};
  grads.insert(grads.begin(), loss);
  return grads;
}

std::vector<at::Tensor> semantic_consistency(const std::vector<at::Tensor>& probs, const at::Tensor& coords,
                                             const at::Tensor& weight, const at::Tensor& inv_count, double scale,
                                             std::vector<int64_t> targets, std::vector<int64_t> sources,
                                             bool need_grad) {
  TORCH_CHECK(!probs.empty() && probs[0].dim() == 5, "probs: expected a list of (B, F, C, h, w)");
  TORCH_CHECK(coords.dim() == 5, "coords: expected (B*Q, S, H, W, 2), got ", coords.sizes());
  const int64_t S = int64_t(probs.size()), B = probs[0].size(0), F = probs[0].size(1), C = probs[0].size(2),
                H = coords.size(2), W = coords.size(3), Q = int64_t(targets.size());
  for (const at::Tensor& p : probs) {
    TORCH_CHECK(p.dim() == 5 && p.size(0) == B && p.size(1) == F && p.size(2) == C && p.size(3) >= 1 &&
                    p.size(3) <= H && p.size(4) >= 1 && p.size(4) <= W,
                "probs: expected every scale (", B, ", ", F, ", ", C, ", h <= ", H, ", w <= ", W, "), got ", p.sizes());
    check_cpu({&p}, coords.scalar_type());
  }
  TORCH_CHECK(H >= 2 && W >= 2, "coords: expected H, W >= 2, got ", coords.sizes());
  TORCH_CHECK(Q > 0 && int64_t(sources.size()) == Q, "target_frames and source_frames: expected one per pair");
  for (int64_t q = 0; q < Q; ++q) {
    TORCH_CHECK(targets[q] >= 0 && targets[q] < F && sources[q] >= 0 && sources[q] < F, "pair frames out of range");
  }
  TORCH_CHECK(coords.sizes() == at::IntArrayRef({B * Q, S, H, W, 2}), "coords: expected (B*Q, S, H, W, 2), got ",
              coords.sizes());
  TORCH_CHECK(weight.sizes() == at::IntArrayRef({B * Q, S, H, W}), "weight: expected (B*Q, S, H, W), got ",
              weight.sizes());
  TORCH_CHECK(inv_count.sizes() == at::IntArrayRef({B * Q, S}), "inv_count: expected (B*Q, S), got ",
              inv_count.sizes());
  check_cpu({&coords, &weight, &inv_count}, coords.scalar_type());
  return AT_DISPATCH_FLOATING_TYPES(coords.scalar_type(), "semantic_consistency", [&] {
    return semantic_impl<scalar_t>(probs, coords, weight, inv_count, scale, targets, sources, need_grad);
  });
}

}  // namespace

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.def("photometric_ssim", &photometric_ssim,
        "L_pho and L_SSIM of S warps per target and their gradients in warped and weight");
  m.def("semantic_consistency", &semantic_consistency, "L_sc of every pair and scale and its gradient in probs");
}
