// Fused trilinear sampling of a channels-last volume at world points, forward and backward
// (spa_lite/render/grid.py is the pure-PyTorch definition these match).
//
// volume [B, X, Y, Z, C] (channels last), points [B, M, 3] (world x, y, z), bounds [B, 2, 3].
// Voxel i has its centre at lo + (i + 0.5) * extent / n (align_corners=False); outside the box the
// index is clamped to the border voxels (padding_mode="border"), and the spatial gradient is zero
// along an axis where it clamps. One pass computes the 8 corner indices and weights once and reads
// all C channels of each corner row (contiguous), instead of one grid_sample per channel group.
// With with_grad, the analytic gradient of channel 0 (the SDF) w.r.t. position comes out as well;
// it is linear in the volume, so the eikonal loss needs only this first-order backward.
// Points and bounds get no gradient (the renderer's sample positions are constants).
//
// Optionally (basis [B, R, NB], M = R * S points in ray order) the SH block — channels
// [sh_start, sh_start + 3 NB), laid out [R(all basis), G(...), B(...)] — is contracted with its
// ray's basis values Y(d) on the fly: the output then holds 3 colour logits Σ_j k_cj Y_j in place
// of the 3 NB coefficients (render/sh.py's colour, before the sigmoid), so the per-sample
// coefficients are never written out.
#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <torch/library.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace {

template <typename T>
struct Corners {
  int64_t idx[8];  // flat voxel index of corner (dx, dy, dz) = bits (4, 2, 1)
  T w[8];          // trilinear weight
  T dw[8][3];      // d weight / d continuous index, per axis
  T scale[3];      // inside ? n / extent : 0 (d index / d world, zero where clamped)
};

template <typename T>
inline void corners(const T* p, const T* lo, const T* hi, const int64_t n[3], Corners<T>& c) {
  int64_t i0[3], i1[3];
  T f[3];
  for (int a = 0; a < 3; ++a) {
    const T ext = hi[a] - lo[a];
    const T u = (p[a] - lo[a]) / ext * static_cast<T>(n[a]) - static_cast<T>(0.5);
    const T top = static_cast<T>(n[a] - 1);
    const bool inside = (u >= 0) && (u <= top);
    const T uc = std::min(std::max(u, static_cast<T>(0)), top);
    const int64_t max0 = std::max<int64_t>(n[a] - 2, 0);
    int64_t k = static_cast<int64_t>(std::floor(uc));
    k = std::min(k, max0);
    i0[a] = k;
    i1[a] = std::min<int64_t>(k + 1, n[a] - 1);
    f[a] = uc - static_cast<T>(k);
    c.scale[a] = inside ? static_cast<T>(n[a]) / ext : static_cast<T>(0);
  }
  for (int k = 0; k < 8; ++k) {
    const int bx = (k >> 2) & 1, by = (k >> 1) & 1, bz = k & 1;
    const int64_t ix = bx ? i1[0] : i0[0], iy = by ? i1[1] : i0[1], iz = bz ? i1[2] : i0[2];
    c.idx[k] = (ix * n[1] + iy) * n[2] + iz;
    const T wx = bx ? f[0] : 1 - f[0], wy = by ? f[1] : 1 - f[1], wz = bz ? f[2] : 1 - f[2];
    const T sx = bx ? 1 : -1, sy = by ? 1 : -1, sz = bz ? 1 : -1;
    c.w[k] = wx * wy * wz;
    c.dw[k][0] = sx * wy * wz;
    c.dw[k][1] = wx * sy * wz;
    c.dw[k][2] = wx * wy * sz;
  }
}

void check_inputs(const at::Tensor& volume, const at::Tensor& points, const at::Tensor& bounds) {
  TORCH_CHECK(volume.dim() == 5, "volume must be [B, X, Y, Z, C], got ", volume.sizes());
  TORCH_CHECK(points.dim() == 3 && points.size(2) == 3, "points must be [B, M, 3], got ", points.sizes());
  TORCH_CHECK(bounds.dim() == 3 && bounds.size(1) == 2 && bounds.size(2) == 3, "bounds must be [B, 2, 3]");
  TORCH_CHECK(points.size(0) == volume.size(0) && bounds.size(0) == volume.size(0), "batch sizes differ");
  TORCH_CHECK(volume.device().is_cpu() && points.device().is_cpu() && bounds.device().is_cpu(), "CPU tensors only");
  TORCH_CHECK(volume.scalar_type() == points.scalar_type() && points.scalar_type() == bounds.scalar_type(),
              "volume, points and bounds must share a dtype");
}

struct ShBlock {
  int64_t start = 0, nb = 0, per_ray = 1;  // nb = 0: no contraction
};

ShBlock sh_block(const at::Tensor& basis, int64_t sh_start, int64_t B, int64_t M, int64_t C) {
  ShBlock sh;
  if (basis.numel() == 0) return sh;
  TORCH_CHECK(basis.dim() == 3 && basis.size(0) == B && M % basis.size(1) == 0, "basis must be [B, R, NB] with M = R * S");
  sh.nb = basis.size(2);
  sh.start = sh_start;
  sh.per_ray = M / basis.size(1);
  TORCH_CHECK(sh_start >= 0 && sh_start + 3 * sh.nb <= C, "the SH block does not fit the volume's channels");
  return sh;
}

std::tuple<at::Tensor, at::Tensor> trilinear_forward(const at::Tensor& volume_in, const at::Tensor& points_in,
                                                     const at::Tensor& bounds_in, bool with_grad,
                                                     const at::Tensor& basis_in, int64_t sh_start) {
  check_inputs(volume_in, points_in, bounds_in);
  const auto volume = volume_in.contiguous();
  const auto points = points_in.contiguous();
  const auto bounds = bounds_in.contiguous();
  const int64_t B = volume.size(0), C = volume.size(4), M = points.size(1);
  const int64_t n[3] = {volume.size(1), volume.size(2), volume.size(3)};
  const int64_t nvox = n[0] * n[1] * n[2];
  const ShBlock sh = sh_block(basis_in, sh_start, B, M, C);
  const auto basis = sh.nb ? basis_in.contiguous() : basis_in;
  const int64_t C_out = sh.nb ? C - 3 * sh.nb + 3 : C;
  auto values = at::empty({B, M, C_out}, volume.options());
  auto grad = with_grad ? at::empty({B, M, 3}, volume.options()) : at::empty({0}, volume.options());
  AT_DISPATCH_FLOATING_TYPES(volume.scalar_type(), "trilinear_forward", [&] {
    const scalar_t* vol = volume.data_ptr<scalar_t>();
    const scalar_t* pts = points.data_ptr<scalar_t>();
    const scalar_t* bnd = bounds.data_ptr<scalar_t>();
    scalar_t* out = values.data_ptr<scalar_t>();
    scalar_t* gout = with_grad ? grad.data_ptr<scalar_t>() : nullptr;
    const scalar_t* bas = sh.nb ? basis.data_ptr<scalar_t>() : nullptr;
    at::parallel_for(0, B * M, 1024, [&](int64_t begin, int64_t end) {
      Corners<scalar_t> c;
      std::vector<scalar_t> full(sh.nb ? C : 0);  // all interpolated channels before the contraction
      for (int64_t i = begin; i < end; ++i) {
        const int64_t b = i / M;
        const scalar_t* lo = bnd + b * 6;
        corners(pts + i * 3, lo, lo + 3, n, c);
        const scalar_t* vb = vol + b * nvox * C;
        scalar_t* o = sh.nb ? full.data() : out + i * C;
        for (int64_t ch = 0; ch < C; ++ch) o[ch] = 0;
        scalar_t g[3] = {0, 0, 0};
        for (int k = 0; k < 8; ++k) {
          const scalar_t* row = vb + c.idx[k] * C;
          const scalar_t w = c.w[k];
          for (int64_t ch = 0; ch < C; ++ch) o[ch] += w * row[ch];
          if (gout) {
            g[0] += c.dw[k][0] * row[0];
            g[1] += c.dw[k][1] * row[0];
            g[2] += c.dw[k][2] * row[0];
          }
        }
        if (gout) {
          for (int a = 0; a < 3; ++a) gout[i * 3 + a] = g[a] * c.scale[a];
        }
        if (sh.nb) {  // [.. sh_start) as is, 3 logits, the channels after the SH block as is
          scalar_t* dst = out + i * C_out;
          const scalar_t* y = bas + (b * (M / sh.per_ray) + (i % M) / sh.per_ray) * sh.nb;
          for (int64_t ch = 0; ch < sh.start; ++ch) dst[ch] = o[ch];
          for (int col = 0; col < 3; ++col) {
            const scalar_t* k = o + sh.start + col * sh.nb;
            scalar_t l = 0;
            for (int64_t j = 0; j < sh.nb; ++j) l += k[j] * y[j];
            dst[sh.start + col] = l;
          }
          for (int64_t ch = sh.start + 3 * sh.nb; ch < C; ++ch) dst[ch - 3 * sh.nb + 3] = o[ch];
        }
      }
    });
  });
  return {values, grad};
}

// grad_values [B, M, C]; grad_spatial [B, M, 3] (of channel 0) or an empty tensor → grad volume.
// With a basis, grad_values has the contracted layout and C is the volume's channel count.
at::Tensor trilinear_backward(const at::Tensor& grad_values_in, const at::Tensor& grad_spatial_in,
                              const at::Tensor& points_in, const at::Tensor& bounds_in, int64_t nx, int64_t ny,
                              int64_t nz, int64_t C, const at::Tensor& basis_in, int64_t sh_start) {
  const auto gv = grad_values_in.contiguous();
  const bool has_gs = grad_spatial_in.numel() > 0;
  const auto gs = has_gs ? grad_spatial_in.contiguous() : grad_spatial_in;
  const auto points = points_in.contiguous();
  const auto bounds = bounds_in.contiguous();
  const int64_t B = gv.size(0), M = gv.size(1), C_in = gv.size(2);
  TORCH_CHECK(points.size(0) == B && points.size(1) == M, "grad_values and points disagree");
  const ShBlock sh = sh_block(basis_in, sh_start, B, M, C);
  const auto basis = sh.nb ? basis_in.contiguous() : basis_in;
  TORCH_CHECK(C_in == (sh.nb ? C - 3 * sh.nb + 3 : C), "grad_values channels do not match the volume");
  const int64_t n[3] = {nx, ny, nz};
  const int64_t nvox = nx * ny * nz;
  auto grad_volume = at::zeros({B, nx, ny, nz, C}, gv.options());
  AT_DISPATCH_FLOATING_TYPES(gv.scalar_type(), "trilinear_backward", [&] {
    const scalar_t* g = gv.data_ptr<scalar_t>();
    const scalar_t* gsp = has_gs ? gs.data_ptr<scalar_t>() : nullptr;
    const scalar_t* pts = points.data_ptr<scalar_t>();
    const scalar_t* bnd = bounds.data_ptr<scalar_t>();
    scalar_t* gvol = grad_volume.data_ptr<scalar_t>();
    const scalar_t* bas = sh.nb ? basis.data_ptr<scalar_t>() : nullptr;
    // one sample's gradient volume per task: scatters of different samples never collide, and
    // each sample's sum runs in point order, so the result does not depend on the thread count
    at::parallel_for(0, B, 1, [&](int64_t b0, int64_t b1) {
      Corners<scalar_t> c;
      std::vector<scalar_t> full(sh.nb ? C : 0);  // the gradient of every interpolated channel
      for (int64_t b = b0; b < b1; ++b) {
        const scalar_t* lo = bnd + b * 6;
        scalar_t* vb = gvol + b * nvox * C;
        for (int64_t m = 0; m < M; ++m) {
          const int64_t i = b * M + m;
          corners(pts + i * 3, lo, lo + 3, n, c);
          const scalar_t* gi = g + i * C_in;
          if (sh.nb) {  // d logit_c / d k_cj = Y_j
            const scalar_t* y = bas + (b * (M / sh.per_ray) + m / sh.per_ray) * sh.nb;
            for (int64_t ch = 0; ch < sh.start; ++ch) full[ch] = gi[ch];
            for (int col = 0; col < 3; ++col) {
              for (int64_t j = 0; j < sh.nb; ++j) full[sh.start + col * sh.nb + j] = gi[sh.start + col] * y[j];
            }
            for (int64_t ch = sh.start + 3 * sh.nb; ch < C; ++ch) full[ch] = gi[ch - 3 * sh.nb + 3];
            gi = full.data();
          }
          scalar_t s[3] = {0, 0, 0};
          if (gsp) {
            for (int a = 0; a < 3; ++a) s[a] = gsp[i * 3 + a] * c.scale[a];
          }
          for (int k = 0; k < 8; ++k) {
            scalar_t* row = vb + c.idx[k] * C;
            const scalar_t w = c.w[k];
            for (int64_t ch = 0; ch < C; ++ch) row[ch] += w * gi[ch];
            if (gsp) row[0] += c.dw[k][0] * s[0] + c.dw[k][1] * s[1] + c.dw[k][2] * s[2];
          }
        }
      }
    });
  });
  return grad_volume;
}

}  // namespace

TORCH_LIBRARY_FRAGMENT(spa_lite, m) {
  m.def("trilinear_forward(Tensor volume, Tensor points, Tensor bounds, bool with_grad, Tensor basis, int sh_start) "
        "-> (Tensor, Tensor)");
  m.def("trilinear_backward(Tensor grad_values, Tensor grad_spatial, Tensor points, Tensor bounds, int nx, int ny, "
        "int nz, int channels, Tensor basis, int sh_start) -> Tensor");
}

TORCH_LIBRARY_IMPL(spa_lite, CPU, m) {
  m.impl("trilinear_forward", &trilinear_forward);
  m.impl("trilinear_backward", &trilinear_backward);
}
