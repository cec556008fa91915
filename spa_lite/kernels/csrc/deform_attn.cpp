// Multi-view deformable attention, forward and backward, over the (voxel, view) pairs where the
// view sees the voxel (spa_lite/model/deform_attn.py holds the pure-PyTorch definition).
//
// value    [B, V, H, W, D]   channels-last projected feature maps, D = heads * head_dim
// ref      [B, V, M, 2]      reference point of each voxel in each view, pixels (u, v)
// visible  [B, V, M]         bool: the view sees the voxel
// offsets  [B, M, NH, P, 2]  sampling offsets, pixels (shared by the views)
// logits   [B, M, NH, P]     query-only attention logits (shared by the views)
// q        [B, M, NH, HD]    query scaled by 1/sqrt(head_dim) (key_from_values), or empty
// out      [B, M, D]         Σ_{visible v, p} softmax_{v, p}(logit + q·s) · s, zero where no view sees
//
// Sampling is grid_sample's bilinear, align_corners=False (pixel centres at integer + 0.5),
// padding_mode="zeros". Per (voxel, head) the sampled head_dim vectors of the visible views are
// kept in a small scratch buffer; nothing of size views × heads × voxels × points is stored, and
// the backward recomputes them.
#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

namespace {

template <typename T>
struct Bilinear {
  int64_t idx[4];  // flat pixel index (y * W + x), or -1 outside the map
  T w[4];
  T dwx[4], dwy[4];  // d weight / d x, d y (pixels)
};

template <typename T>
inline void bilinear(T u, T v, int64_t H, int64_t W, Bilinear<T>& s) {
  const T x = u - static_cast<T>(0.5), y = v - static_cast<T>(0.5);
  const T xf = std::floor(x), yf = std::floor(y);
  const int64_t x0 = static_cast<int64_t>(xf), y0 = static_cast<int64_t>(yf);
  const T fx = x - xf, fy = y - yf;
  for (int k = 0; k < 4; ++k) {
    const int dx = k & 1, dy = k >> 1;
    const int64_t xi = x0 + dx, yi = y0 + dy;
    const T wx = dx ? fx : 1 - fx, wy = dy ? fy : 1 - fy;
    const bool in = xi >= 0 && xi < W && yi >= 0 && yi < H;
    s.idx[k] = in ? yi * W + xi : -1;
    s.w[k] = wx * wy;
    s.dwx[k] = (dx ? 1 : -1) * wy;
    s.dwy[k] = wx * (dy ? 1 : -1);
  }
}

struct Shapes {
  int64_t B, V, H, W, D, M, NH, P, HD;
};

Shapes check_inputs(const at::Tensor& value, const at::Tensor& ref, const at::Tensor& visible,
                    const at::Tensor& offsets, const at::Tensor& logits, const at::Tensor& q) {
  TORCH_CHECK(value.dim() == 5, "value must be [B, V, H, W, D], got ", value.sizes());
  Shapes s{value.size(0), value.size(1), value.size(2), value.size(3), value.size(4), ref.size(2),
           offsets.size(2), offsets.size(3), 0};
  TORCH_CHECK(ref.dim() == 4 && ref.size(0) == s.B && ref.size(1) == s.V && ref.size(3) == 2, "ref must be [B, V, M, 2]");
  TORCH_CHECK(visible.dim() == 3 && visible.size(0) == s.B && visible.size(1) == s.V && visible.size(2) == s.M &&
              visible.scalar_type() == at::kBool, "visible must be a bool [B, V, M]");
  TORCH_CHECK(offsets.dim() == 5 && offsets.size(0) == s.B && offsets.size(1) == s.M && offsets.size(4) == 2,
              "offsets must be [B, M, heads, points, 2]");
  TORCH_CHECK(logits.dim() == 4 && logits.size(0) == s.B && logits.size(1) == s.M && logits.size(2) == s.NH &&
              logits.size(3) == s.P, "logits must be [B, M, heads, points]");
  TORCH_CHECK(s.D % s.NH == 0, "value channels must be divisible by heads");
  s.HD = s.D / s.NH;
  if (q.numel() > 0) {
    TORCH_CHECK(q.dim() == 4 && q.size(0) == s.B && q.size(1) == s.M && q.size(2) == s.NH && q.size(3) == s.HD,
                "q must be [B, M, heads, head_dim]");
  }
  for (const auto* t : {&value, &ref, &offsets, &logits}) {
    TORCH_CHECK(t->device().is_cpu() && t->scalar_type() == value.scalar_type(), "CPU tensors of one dtype only");
  }
  return s;
}

// Sample the visible views' head vectors of one (b, m, h) into smp [nv * P * HD], their corners
// into bil [nv * P], and the softmax weights into a [nv * P]; views[0..nv) lists the visible views.
// HDC: head_dim known at compile time (0 = read it from Shapes), so the short per-channel loops
// unroll and vectorise for the common sizes.
template <typename T, int HDC>
inline void sample_and_weigh(const Shapes& s, int64_t b, int64_t m, int64_t h, const T* val, const T* ref,
                             const T* off, const T* lg, const T* qv, const int64_t* views, int64_t nv, T* smp,
                             Bilinear<T>* bil, T* a) {
  const int64_t P = s.P, HD = HDC ? HDC : s.HD, D = s.D;
  T mx = -std::numeric_limits<T>::infinity();
  for (int64_t iv = 0; iv < nv; ++iv) {
    const int64_t v = views[iv];
    const T* r = ref + ((b * s.V + v) * s.M + m) * 2;
    const T* vmap = val + (b * s.V + v) * s.H * s.W * D + h * HD;
    for (int64_t p = 0; p < P; ++p) {
      const T* o = off + (((b * s.M + m) * s.NH + h) * P + p) * 2;
      Bilinear<T>& c = bil[iv * P + p];
      bilinear(r[0] + o[0], r[1] + o[1], s.H, s.W, c);
      T* out = smp + (iv * P + p) * HD;
      for (int64_t e = 0; e < HD; ++e) out[e] = 0;
      for (int k = 0; k < 4; ++k) {
        if (c.idx[k] < 0) continue;
        const T* row = vmap + c.idx[k] * D;
        const T w = c.w[k];
        for (int64_t e = 0; e < HD; ++e) out[e] += w * row[e];
      }
      T l = lg[((b * s.M + m) * s.NH + h) * P + p];
      if (qv) {
        const T* qq = qv + ((b * s.M + m) * s.NH + h) * HD;
        T dot = 0;
        for (int64_t e = 0; e < HD; ++e) dot += qq[e] * out[e];
        l += dot;
      }
      a[iv * P + p] = l;
      mx = std::max(mx, l);
    }
  }
  T sum = 0;
  for (int64_t j = 0; j < nv * P; ++j) {
    a[j] = std::exp(a[j] - mx);
    sum += a[j];
  }
  for (int64_t j = 0; j < nv * P; ++j) a[j] /= sum;
}

template <typename scalar_t, int HDC>
void forward_impl(const Shapes& s, const scalar_t* val, const scalar_t* rf, const bool* vis, const scalar_t* off,
                  const scalar_t* lg, const scalar_t* qv, scalar_t* o) {
  const int64_t HD = HDC ? HDC : s.HD;
  at::parallel_for(0, s.B * s.M, 256, [&](int64_t begin, int64_t end) {
    std::vector<int64_t> views(s.V);
    std::vector<scalar_t> smp(s.V * s.P * HD), a(s.V * s.P);
    std::vector<Bilinear<scalar_t>> bil(s.V * s.P);
    for (int64_t i = begin; i < end; ++i) {
      const int64_t b = i / s.M, m = i % s.M;
      int64_t nv = 0;
      for (int64_t v = 0; v < s.V; ++v) {
        if (vis[(b * s.V + v) * s.M + m]) views[nv++] = v;
      }
      if (nv == 0) continue;
      for (int64_t h = 0; h < s.NH; ++h) {
        sample_and_weigh<scalar_t, HDC>(s, b, m, h, val, rf, off, lg, qv, views.data(), nv, smp.data(), bil.data(),
                                        a.data());
        scalar_t* oh = o + i * s.D + h * HD;
        for (int64_t j = 0; j < nv * s.P; ++j) {
          const scalar_t* sj = smp.data() + j * HD;
          for (int64_t e = 0; e < HD; ++e) oh[e] += a[j] * sj[e];
        }
      }
    }
  });
}

#define SPA_DISPATCH_HEAD_DIM(hd, FN, ...) \
  switch (hd) {                            \
    case 8: FN<scalar_t, 8>(__VA_ARGS__); break;   \
    case 16: FN<scalar_t, 16>(__VA_ARGS__); break; \
    case 32: FN<scalar_t, 32>(__VA_ARGS__); break; \
    default: FN<scalar_t, 0>(__VA_ARGS__);         \
  }

at::Tensor deform_attn_forward(const at::Tensor& value_in, const at::Tensor& ref_in, const at::Tensor& visible_in,
                               const at::Tensor& offsets_in, const at::Tensor& logits_in, const at::Tensor& q_in) {
  const Shapes s = check_inputs(value_in, ref_in, visible_in, offsets_in, logits_in, q_in);
  const auto value = value_in.contiguous(), ref = ref_in.contiguous(), visible = visible_in.contiguous();
  const auto offsets = offsets_in.contiguous(), logits = logits_in.contiguous();
  const bool has_q = q_in.numel() > 0;
  const auto q = has_q ? q_in.contiguous() : q_in;
  auto out = at::zeros({s.B, s.M, s.D}, value.options());
  AT_DISPATCH_FLOATING_TYPES(value.scalar_type(), "deform_attn_forward", [&] {
    SPA_DISPATCH_HEAD_DIM(s.HD, forward_impl, s, value.data_ptr<scalar_t>(), ref.data_ptr<scalar_t>(),
                          visible.data_ptr<bool>(), offsets.data_ptr<scalar_t>(), logits.data_ptr<scalar_t>(),
                          has_q ? q.data_ptr<scalar_t>() : nullptr, out.data_ptr<scalar_t>());
  });
  return out;
}

template <typename scalar_t, int HDC>
void backward_impl(const Shapes& s, const scalar_t* go, const scalar_t* val, const scalar_t* rf, const bool* vis,
                   const scalar_t* off, const scalar_t* lg, const scalar_t* qv, scalar_t* gval, scalar_t* gref,
                   scalar_t* goff, scalar_t* glg, scalar_t* gq) {
  const int64_t HD = HDC ? HDC : s.HD;
  // one sample per task: the value-gradient scatters of different samples never collide, and
  // within a sample they run in voxel order (the same sums for any thread count)
  at::parallel_for(0, s.B, 1, [&](int64_t b0, int64_t b1) {
    std::vector<int64_t> views(s.V);
    std::vector<scalar_t> smp(s.V * s.P * HD), a(s.V * s.P), dl(s.V * s.P), ds(HD);
    std::vector<Bilinear<scalar_t>> bil(s.V * s.P);
    for (int64_t b = b0; b < b1; ++b) {
      for (int64_t m = 0; m < s.M; ++m) {
        int64_t nv = 0;
        for (int64_t v = 0; v < s.V; ++v) {
          if (vis[(b * s.V + v) * s.M + m]) views[nv++] = v;
        }
        if (nv == 0) continue;
        const int64_t i = b * s.M + m;
        for (int64_t h = 0; h < s.NH; ++h) {
          sample_and_weigh<scalar_t, HDC>(s, b, m, h, val, rf, off, lg, qv, views.data(), nv, smp.data(), bil.data(),
                                          a.data());
          const scalar_t* g = go + i * s.D + h * HD;
          // softmax backward: d logit_j = a_j (g·s_j − Σ_k a_k g·s_k)
          scalar_t mean = 0;
          for (int64_t j = 0; j < nv * s.P; ++j) {
            const scalar_t* sj = smp.data() + j * HD;
            scalar_t d = 0;
            for (int64_t e = 0; e < HD; ++e) d += g[e] * sj[e];
            dl[j] = d;
            mean += a[j] * d;
          }
          for (int64_t j = 0; j < nv * s.P; ++j) dl[j] = a[j] * (dl[j] - mean);
          const int64_t mh = (b * s.M + m) * s.NH + h;
          const scalar_t* qq = qv ? qv + mh * HD : nullptr;
          for (int64_t iv = 0; iv < nv; ++iv) {
            const int64_t v = views[iv];
            scalar_t* vmap_g = gval + (b * s.V + v) * s.H * s.W * s.D + h * HD;
            const scalar_t* vmap = val + (b * s.V + v) * s.H * s.W * s.D + h * HD;
            scalar_t* gr = gref + ((b * s.V + v) * s.M + m) * 2;
            for (int64_t p = 0; p < s.P; ++p) {
              const int64_t j = iv * s.P + p;
              glg[mh * s.P + p] += dl[j];
              const scalar_t* sj = smp.data() + j * HD;
              if (qq) {
                scalar_t* gqq = gq + mh * HD;
                for (int64_t e = 0; e < HD; ++e) gqq[e] += dl[j] * sj[e];
                // d sampled = a g + d logit · q (the sampled value is also a key)
                for (int64_t e = 0; e < HD; ++e) ds[e] = a[j] * g[e] + dl[j] * qq[e];
              } else {
                for (int64_t e = 0; e < HD; ++e) ds[e] = a[j] * g[e];
              }
              const Bilinear<scalar_t>& c = bil[j];
              scalar_t gx = 0, gy = 0;
              for (int k = 0; k < 4; ++k) {
                if (c.idx[k] < 0) continue;
                const scalar_t* row = vmap + c.idx[k] * s.D;
                scalar_t* grow = vmap_g + c.idx[k] * s.D;
                scalar_t dot = 0;
                for (int64_t e = 0; e < HD; ++e) {
                  grow[e] += c.w[k] * ds[e];
                  dot += row[e] * ds[e];
                }
                gx += c.dwx[k] * dot;
                gy += c.dwy[k] * dot;
              }
              scalar_t* go2 = goff + (mh * s.P + p) * 2;
              go2[0] += gx;
              go2[1] += gy;
              gr[0] += gx;
              gr[1] += gy;
            }
          }
        }
      }
    }
  });
}

// → grad value [B, V, H, W, D], ref [B, V, M, 2], offsets, logits, q (empty when q is).
std::tuple<at::Tensor, at::Tensor, at::Tensor, at::Tensor, at::Tensor> deform_attn_backward(
    const at::Tensor& grad_out_in, const at::Tensor& value_in, const at::Tensor& ref_in,
    const at::Tensor& visible_in, const at::Tensor& offsets_in, const at::Tensor& logits_in,
    const at::Tensor& q_in) {
  const Shapes s = check_inputs(value_in, ref_in, visible_in, offsets_in, logits_in, q_in);
  const auto grad_out = grad_out_in.contiguous();
  const auto value = value_in.contiguous(), ref = ref_in.contiguous(), visible = visible_in.contiguous();
  const auto offsets = offsets_in.contiguous(), logits = logits_in.contiguous();
  const bool has_q = q_in.numel() > 0;
  const auto q = has_q ? q_in.contiguous() : q_in;
  auto g_value = at::zeros_like(value);
  auto g_ref = at::zeros_like(ref);
  auto g_off = at::zeros_like(offsets);
  auto g_logits = at::zeros_like(logits);
  auto g_q = has_q ? at::zeros_like(q) : at::empty({0}, value.options());
  AT_DISPATCH_FLOATING_TYPES(value.scalar_type(), "deform_attn_backward", [&] {
    SPA_DISPATCH_HEAD_DIM(s.HD, backward_impl, s, grad_out.data_ptr<scalar_t>(), value.data_ptr<scalar_t>(),
                          ref.data_ptr<scalar_t>(), visible.data_ptr<bool>(), offsets.data_ptr<scalar_t>(),
                          logits.data_ptr<scalar_t>(), has_q ? q.data_ptr<scalar_t>() : nullptr,
                          g_value.data_ptr<scalar_t>(), g_ref.data_ptr<scalar_t>(), g_off.data_ptr<scalar_t>(),
                          g_logits.data_ptr<scalar_t>(), has_q ? g_q.data_ptr<scalar_t>() : nullptr);
  });
  return {g_value, g_ref, g_off, g_logits, g_q};
}

}  // namespace

TORCH_LIBRARY_FRAGMENT(spa_lite, m) {
  m.def("deform_attn_forward(Tensor value, Tensor ref, Tensor visible, Tensor offsets, Tensor logits, Tensor q) -> Tensor");
  m.def("deform_attn_backward(Tensor grad_out, Tensor value, Tensor ref, Tensor visible, Tensor offsets, "
        "Tensor logits, Tensor q) -> (Tensor, Tensor, Tensor, Tensor, Tensor)");
}

TORCH_LIBRARY_IMPL(spa_lite, CPU, m) {
  m.impl("deform_attn_forward", &deform_attn_forward);
  m.impl("deform_attn_backward", &deform_attn_backward);
}
