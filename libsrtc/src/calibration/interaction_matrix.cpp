// Synthetic interaction matrix of the virtual DM (see interaction_matrix.hpp and
// libsrtc/doc/interaction_matrix.md for the derivation of the exact fast method).
#include "srtc/calibration/interaction_matrix.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <complex>
#include <exception>
#include <mutex>
#include <thread>

#include "srtc/calibration/angle_table.hpp"
#include "srtc/core/error.hpp"
#include "srtc/core/threads.hpp"
#include "srtc/core/timer.hpp"
#include "srtc/core/units.hpp"
#include "srtc/linalg/fft.hpp"

namespace srtc::calibration {
namespace {

constexpr EnumName<ImMethod> kMethodNames[] = {{ImMethod::kFast, "fast"}, {ImMethod::kBrute, "brute"}};
constexpr EnumName<CalibrationPupil> kPupilNames[] = {{CalibrationPupil::kEnvelope, "envelope"},
                                                      {CalibrationPupil::kActual, "actual"},
                                                      {CalibrationPupil::kTable, "table"}};
constexpr int kFaces = 4;
/// Two influence functions share a template when their values agree to this (they are computed by
/// the same bilinear formula, so they agree to rounding).
constexpr double kPatternTolerance = 1e-12;
/// Fast method: actuators processed together (neighbours share the memory reads of the reference
/// fields and templates; with 8 a block's per-pixel-column working set, ~25 kB by count, stays in
/// L1; 8 against 1 measured 1.7x less CPU on metis-lite, see libsrtc/doc/performance.md).
constexpr int kBlock = 8;
/// Progress is polled at this period while worker threads run.
constexpr auto kProgressPeriod = std::chrono::milliseconds(200);

using cfloat = std::complex<float>;

// Run-time dispatched clones of the fast kernel (GCC ifunc on x86-64 Linux); elsewhere one version
// compiled for the build's target.
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define SRTC_IM_CLONES __attribute__((target_clones("arch=x86-64-v4", "arch=x86-64-v3", "default")))
#else
#define SRTC_IM_CLONES
#endif

/// exp(i theta) - 1 = 2 i sin(theta / 2) exp(i theta / 2), accurate for small theta.
std::complex<double> expm1i(double theta) {
  return std::polar(2.0 * std::sin(0.5 * theta), 0.5 * theta + 0.5 * units::kPi);
}

/// One influence-function shape: offsets (dy, dx) >= 0 from the support corner and values h.
struct Pattern {
  std::vector<int> dy, dx;
  std::vector<double> h;
  bool same_as(const Pattern& o) const {
    if (dy != o.dy || dx != o.dx) return false;
    for (std::size_t i = 0; i < h.size(); ++i)
      if (std::abs(h[i] - o.h[i]) > kPatternTolerance) return false;
    return true;
  }
};

struct Support {
  int corner_y = 0, corner_x = 0;  // pupil-grid pixel of the support corner
  int pattern = 0;
  std::vector<int> edge_entries;   // pattern entries with |A - 1| > edge_tolerance
  std::vector<double> edge_amplitude;
};

/// The support of every requested actuator, grouped into patterns; entries whose pupil amplitude A
/// has |A - 1| > edge_tolerance are the edge entries.
void extract_supports(const dm::VirtualDm& vdm, const std::vector<int>& actuators, int n_pupil,
                      const geometry::Map& pupil, double edge_tolerance, std::vector<Pattern>& patterns,
                      std::vector<Support>& supports) {
  const auto& v2p = vdm.v2p();
  for (int j : actuators) {
    std::vector<std::tuple<int, int, double>> e;  // (ix, iy, h)
    for (Eigen::SparseMatrix<double>::InnerIterator it(v2p, j); it; ++it)
      if (it.value() != 0.0) e.emplace_back(static_cast<int>(it.row() / n_pupil), static_cast<int>(it.row() % n_pupil), it.value());
    if (e.empty()) throw InvalidArgument(expected_got("VDM influence function " + std::to_string(j), "non-empty", "empty"));
    std::sort(e.begin(), e.end());
    Support s;
    s.corner_x = std::get<0>(e.front());
    s.corner_y = n_pupil;
    for (const auto& t : e) s.corner_y = std::min(s.corner_y, std::get<1>(t));
    Pattern p;
    for (const auto& t : e) {
      p.dx.push_back(std::get<0>(t) - s.corner_x);
      p.dy.push_back(std::get<1>(t) - s.corner_y);
      p.h.push_back(std::get<2>(t));
    }
    auto found = std::find_if(patterns.begin(), patterns.end(), [&](const Pattern& q) { return q.same_as(p); });
    s.pattern = static_cast<int>(found - patterns.begin());
    if (found == patterns.end()) patterns.push_back(p);
    const Pattern& pat = patterns[s.pattern];
    for (std::size_t i = 0; i < pat.h.size(); ++i) {
      const double a = pupil(s.corner_y + pat.dy[i], s.corner_x + pat.dx[i]);
      if (std::abs(a - 1.0) > edge_tolerance) {
        s.edge_entries.push_back(static_cast<int>(i));
        s.edge_amplitude.push_back(a);
      }
    }
    supports.push_back(std::move(s));
  }
}

/// A complex field stored as two planes (real, imaginary), column-major with stride `rows`, so
/// that every kernel loop is a plain element-wise float loop (no shuffles to vectorise).
struct Planes {
  std::vector<float> re, im;
  void resize(std::size_t n) {
    re.assign(n, 0.0f);
    im.assign(n, 0.0f);
  }
};

/// A periodic N x N response unrolled on the window [lo, lo + w)^2 of offsets (no modulo in the kernel).
Planes unroll(const cfloat* r, int n, int lo, int w) {
  Planes ext;
  ext.resize(static_cast<std::size_t>(w) * w);
  for (int x = 0; x < w; ++x) {
    const int sx = ((lo + x) % n + n) % n;
    for (int y = 0; y < w; ++y) {
      const int sy = ((lo + y) % n + n) % n;
      const cfloat v = r[sy + static_cast<std::size_t>(n) * sx];
      ext.re[y + static_cast<std::size_t>(w) * x] = v.real();
      ext.im[y + static_cast<std::size_t>(w) * x] = v.imag();
    }
  }
  return ext;
}

/// Runs body(i) for i in [0, count) on n_threads workers, reporting progress from this thread.
template <class Body>
void parallel_for(int count, int n_threads, const ProgressFn& progress, std::string_view stage, Body body) {
  std::atomic<int> next{0}, done{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto worker = [&] {
    for (;;) {
      const int i = next.fetch_add(1);
      if (i >= count) return;
      try {
        body(i);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (!error) error = std::current_exception();
        next = count;
      }
      done.fetch_add(1);
    }
  };
  std::vector<std::thread> threads;
  for (int t = 0; t < std::min(n_threads, std::max(count, 1)); ++t) threads.emplace_back(worker);
  if (progress) {
    while (done.load() < count && !error) {
      std::this_thread::sleep_for(kProgressPeriod);
      report_progress(progress, stage, static_cast<double>(done.load()) / std::max(count, 1));
    }
  }
  for (auto& t : threads) t.join();
  if (error) std::rethrow_exception(error);
  report_progress(progress, stage, 1.0);
}

// The kernels below run at every detector pixel, modulation point and actuator (and edge entry):
// they are compiled with floating-point contraction so that the FMA clones of the block kernel use
// fused multiply-adds (-std=c++20 turns contraction off by default).
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC push_options
#pragma GCC optimize("fp-contract=fast")
#endif

/// D += c G over n pixels, for both signs at once (the edge pixels' G is shared by the two signs):
/// dp += cp g, dm += cm g (complex, planes).
[[gnu::always_inline]] inline void add_edge(int n, float cpr, float cpi, float cmr, float cmi,
                                            const float* __restrict gr, const float* __restrict gi,
                                            float* __restrict dpr, float* __restrict dpi, float* __restrict dmr,
                                            float* __restrict dmi) {
  for (int i = 0; i < n; ++i) {
    const float a = gr[i], b = gi[i];
    dpr[i] += cpr * a - cpi * b;
    dpi[i] += cpr * b + cpi * a;
    dmr[i] += cmr * a - cmi * b;
    dmi[i] += cmr * b + cmi * a;
  }
}

/// Two edge entries per pass (halves the read-modify-write of the scratch D).
[[gnu::always_inline]] inline void add_edge2(int n, const float* c1, const float* c2, const float* __restrict g1r,
                                             const float* __restrict g1i, const float* __restrict g2r,
                                             const float* __restrict g2i, float* __restrict dpr,
                                             float* __restrict dpi, float* __restrict dmr, float* __restrict dmi) {
  const float p1r = c1[0], p1i = c1[1], m1r = c1[2], m1i = c1[3];
  const float p2r = c2[0], p2i = c2[1], m2r = c2[2], m2i = c2[3];
  for (int i = 0; i < n; ++i) {
    const float a1 = g1r[i], b1 = g1i[i], a2 = g2r[i], b2 = g2i[i];
    dpr[i] += (p1r * a1 - p1i * b1) + (p2r * a2 - p2i * b2);
    dpi[i] += (p1r * b1 + p1i * a1) + (p2r * b2 + p2i * a2);
    dmr[i] += (m1r * a1 - m1i * b1) + (m2r * a2 - m2i * b2);
    dmi[i] += (m1r * b1 + m1i * a1) + (m2r * b2 + m2i * a2);
  }
}

/// The weighted intensity change of both signs accumulated over n pixels:
///   col_s += w_k (2 Re(conj(E0) ph D_s) + |D_s|^2),   s = +, -
/// with cr + i ci = 2 w_k ph (|ph| = 1, so |ph D|^2 = |D|^2).
[[gnu::always_inline]] inline void add_intensity(int n, float cr, float ci, float wk, const float* __restrict er,
                                                 const float* __restrict ei, const float* __restrict dpr,
                                                 const float* __restrict dpi, const float* __restrict dmr,
                                                 const float* __restrict dmi, float* __restrict colp,
                                                 float* __restrict colm) {
  for (int i = 0; i < n; ++i) {
    const float e_r = er[i], e_i = ei[i];
    const float pr = dpr[i], pi = dpi[i], mr = dmr[i], mi = dmi[i];
    // Re(conj(E0) D) and Im(conj(E0) D)
    const float pa = e_r * pr + e_i * pi, pb = e_r * pi - e_i * pr;
    const float ma = e_r * mr + e_i * mi, mb = e_r * mi - e_i * mr;
    colp[i] += (cr * pa - ci * pb) + wk * (pr * pr + pi * pi);
    colm[i] += (cr * ma - ci * mb) + wk * (mr * mr + mi * mi);
  }
}

/// Templates of one influence-function shape: R_{sigma,k} = L[tau_{sigma,k}] unrolled on the offset
/// window, kappa_{sigma,k}(u) = tau_{sigma,k}(u) exp(i ramp(u)) for the edge corrections.
struct Templates {
  std::vector<Planes> r[2];                     // [sigma][k]
  std::vector<std::vector<cfloat>> kappa[2];    // [sigma][k][entry]
};

/// Per-actuator state of a block of the fast method.
struct Column {
  int qx = 0, qy = 0, ne = 0;         // array corner Q of the support, edge entries
  std::vector<float> acc[2];          // [sigma] 4 faces x ns x ns, binned
  std::vector<float> colp, colm;      // per-pixel sums of the current subaperture column
  std::vector<float> cr, ci;          // [k] 2 w_k ph_k
  std::vector<float> ce;              // [k][e] c'_{k,+,e}, c'_{k,-,e} (4 floats)
  std::vector<std::ptrdiff_t> gshift; // [e] offset of g(x - Q - u_e) from the template's offset
};

/// What the fast kernel reads (layout of the detector windows, reference fields, g, templates).
struct FastInputs {
  int n_mod = 0, ns = 0, p = 0, xlo = 0, zlo = 0;
  std::size_t box = 0, w = 0;
  std::array<int, kFaces> image_x0{}, image_y0{};
  const int* row_lo = nullptr;
  const int* row_hi = nullptr;
  const float* wk = nullptr;               // [k]
  const std::vector<Planes>* e0 = nullptr; // [k], box x box
  const Planes* g = nullptr;               // w x w
  const Templates* tp = nullptr;
};

/// The binned intensity changes of a block of actuators (cols[b].acc). Loop order: face,
/// subaperture column, pixel column, modulation point, actuator: the pixel column of E0_k and
/// R_{sigma,k} read from memory is reused from L1 by the whole block, the edge pixels' g(x - Q - u)
/// by the 2 n_mod (sign, modulation) pairs, and both signs share every load. The weighted intensity
/// changes of the p pixel columns of a subaperture column are summed per pixel, then binned once.
/// Compiled for AVX-512, AVX2+FMA and baseline x86-64 where the compiler supports function clones
/// (chosen at run time: the default build uses the machine's vector units).
SRTC_IM_CLONES
void accumulate_block(const FastInputs& in, Column* cols, int nb, float* __restrict dpr, float* __restrict dpi,
                      float* __restrict dmr, float* __restrict dmi) {
  const int ns = in.ns, p = in.p;
  const std::size_t face = static_cast<std::size_t>(ns) * ns;
  const Planes& g = *in.g;
  for (int q = 0; q < kFaces; ++q) {
    for (int bx = 0; bx < ns; ++bx) {
      if (in.row_hi[bx] <= in.row_lo[bx]) continue;
      const int rows = in.row_hi[bx] - in.row_lo[bx], len = rows * p;
      const int ya = in.image_y0[q] + in.row_lo[bx] * p;
      for (int b = 0; b < nb; ++b) {
        std::fill(cols[b].colp.begin(), cols[b].colp.begin() + len, 0.0f);
        std::fill(cols[b].colm.begin(), cols[b].colm.begin() + len, 0.0f);
      }
      for (int cx = bx * p; cx < (bx + 1) * p; ++cx) {
        const int xa = in.image_x0[q] + cx;
        const std::size_t eoff = (ya - in.xlo) + in.box * (xa - in.xlo);
        for (int k = 0; k < in.n_mod; ++k) {
          const float* er = (*in.e0)[k].re.data() + eoff;
          const float* ei = (*in.e0)[k].im.data() + eoff;
          const Planes& rp = in.tp->r[0][k];
          const Planes& rm = in.tp->r[1][k];
          const float wk = in.wk[k];
          for (int b = 0; b < nb; ++b) {
            Column& c = cols[b];
            const std::size_t roff = (ya - c.qy - in.zlo) + in.w * (xa - c.qx - in.zlo);
            const float *rpr = rp.re.data() + roff, *rpi = rp.im.data() + roff;
            const float *rmr = rm.re.data() + roff, *rmi = rm.im.data() + roff;
            if (c.ne == 0) {
              add_intensity(len, c.cr[k], c.ci[k], wk, er, ei, rpr, rpi, rmr, rmi, c.colp.data(), c.colm.data());
              continue;
            }
            // D_sigma = R_sigma + sum_e c'_e g(x - Q - u_e)
            const float* ck = c.ce.data() + static_cast<std::size_t>(k) * c.ne * 4;
            for (int i = 0; i < len; ++i) {
              dpr[i] = rpr[i];
              dpi[i] = rpi[i];
              dmr[i] = rmr[i];
              dmi[i] = rmi[i];
            }
            int e = 0;
            for (; e + 1 < c.ne; e += 2) {
              const std::size_t g1 = roff + c.gshift[e], g2 = roff + c.gshift[e + 1];
              add_edge2(len, ck + 4 * e, ck + 4 * (e + 1), g.re.data() + g1, g.im.data() + g1, g.re.data() + g2,
                        g.im.data() + g2, dpr, dpi, dmr, dmi);
            }
            if (e < c.ne) {
              const std::size_t g1 = roff + c.gshift[e];
              add_edge(len, ck[4 * e], ck[4 * e + 1], ck[4 * e + 2], ck[4 * e + 3], g.re.data() + g1,
                       g.im.data() + g1, dpr, dpi, dmr, dmi);
            }
            add_intensity(len, c.cr[k], c.ci[k], wk, er, ei, dpr, dpi, dmr, dmi, c.colp.data(), c.colm.data());
          }
        }
      }
      for (int b = 0; b < nb; ++b) {
        Column& c = cols[b];
        float* ap = c.acc[0].data() + q * face + static_cast<std::size_t>(ns) * bx + in.row_lo[bx];
        float* am = c.acc[1].data() + q * face + static_cast<std::size_t>(ns) * bx + in.row_lo[bx];
        for (int r = 0; r < rows; ++r) {
          float sp = 0.0f, sm = 0.0f;
          for (int jj = 0; jj < p; ++jj) {
            sp += c.colp[r * p + jj];
            sm += c.colm[r * p + jj];
          }
          ap[r] += sp;
          am[r] += sm;
        }
      }
    }
  }
}
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC pop_options
#endif

/// Push-pull columns. Both methods write the pushed frame as E0_k + dF_jk and accumulate the exact
/// intensity change dI = 2 Re(conj(E0_k) dF) + |dF|^2 (no cancellation of |E0|^2 in single precision);
/// the frames are I0 + dI in double. fast: dF from the shifted template responses (no FFT per push);
/// brute: dF = L[dE_jk] by a full FFT pair per push and modulation point.
Eigen::MatrixXd push_pull_columns(wfs::PyramidWfs& wfs, const dm::VirtualDm& vdm, const std::vector<int>& actuators,
                                  bool brute, int n_threads, double edge_tolerance, const ProgressFn& progress,
                                  ImReport* report) {
  Timer setup_timer;
  const auto& l = wfs.layout();
  const int n = l.n_fft, np = l.n_pupil, ns = l.n_sub, p = l.p, o = l.pupil_offset;
  const int n_mod = wfs.n_modulation_points();
  const double a = vdm.options().push_amplitude_m;
  const double k0 = 2.0 * units::kPi / wfs.options().wavelength_m;
  const std::size_t nn = static_cast<std::size_t>(n) * n;
  const auto& tilts = wfs.modulation_tilts();
  const auto& weights = wfs.modulation_weights();

  std::vector<Pattern> patterns;
  std::vector<Support> supports;
  // The brute force is exact whatever the pupil: its support list only needs the patterns.
  extract_supports(vdm, actuators, np, wfs.pupil(), brute ? 0.0 : edge_tolerance, patterns, supports);

  // Windows: detector pixels x in [xlo, xhi] (bounding box of the four images); offsets
  // z = x - Q - u with Q the array corner of a support, u its entry offset.
  const int xlo = o - l.image_shift, xhi = o + l.image_shift + np - 1;
  int qmin = np, qmax = 0, umax = 0;
  for (const auto& s : supports) {
    qmin = std::min({qmin, s.corner_x, s.corner_y});
    qmax = std::max({qmax, s.corner_x, s.corner_y});
  }
  for (const auto& pt : patterns)
    for (std::size_t i = 0; i < pt.h.size(); ++i) umax = std::max({umax, pt.dx[i], pt.dy[i]});
  const int zlo = xlo - (o + qmax) - umax, zhi = xhi - (o + qmin);
  const int w = zhi - zlo + 1;
  const int box = xhi - xlo + 1;
  const std::size_t boxx = static_cast<std::size_t>(box), ww = static_cast<std::size_t>(w);

  cfloat* buf = linalg::Fft2f::allocate(nn);
  struct BufferGuard {
    cfloat* p;
    ~BufferGuard() { linalg::Fft2f::release(p); }
  } guard{buf};

  // Reference fields E0_k = L[A exp(i alpha_k . (x - C))] on the image bounding box.
  const double c = 0.5 * (np - 1);
  std::vector<Planes> e0(n_mod);
  for (int k = 0; k < n_mod; ++k) {
    std::fill(buf, buf + nn, cfloat(0.0f, 0.0f));
    for (int ix = 0; ix < np; ++ix)
      for (int iy = 0; iy < np; ++iy)
        buf[(o + iy) + static_cast<std::size_t>(n) * (o + ix)] =
            cfloat(std::polar(wfs.pupil()(iy, ix), tilts[k].x() * (ix - c) + tilts[k].y() * (iy - c)));
    wfs.apply_optics(buf);
    e0[k].resize(boxx * boxx);
    for (int x = 0; x < box; ++x)
      for (int y = 0; y < box; ++y) {
        const cfloat v = buf[(xlo + y) + static_cast<std::size_t>(n) * (xlo + x)];
        e0[k].re[y + boxx * x] = v.real();
        e0[k].im[y + boxx * x] = v.imag();
      }
    report_progress(progress, "imat (templates)", 0.5 * (k + 1) / n_mod);
  }
  // Impulse response g = L[delta_0].
  std::fill(buf, buf + nn, cfloat(0.0f, 0.0f));
  buf[0] = 1.0f;
  wfs.apply_optics(buf);
  const Planes g = unroll(buf, n, zlo, w);

  // Templates R_{P,sigma,k} = L[tau] with tau(u) = exp(i alpha_k . u) (exp(i sigma k0 a h(u)) - 1) at
  // array offset u; kappa_{P,sigma,k}(u) = tau(u) exp(i ramp(u)) for the edge corrections.
  std::vector<Templates> tpl(patterns.size());
  for (std::size_t ip = 0; ip < (brute ? 0 : patterns.size()); ++ip) {
    const Pattern& pt = patterns[ip];
    for (int sg = 0; sg < 2; ++sg) {
      const double sigma = sg == 0 ? 1.0 : -1.0;
      tpl[ip].r[sg].resize(n_mod);
      tpl[ip].kappa[sg].resize(n_mod);
      for (int k = 0; k < n_mod; ++k) {
        std::fill(buf, buf + nn, cfloat(0.0f, 0.0f));
        for (std::size_t e = 0; e < pt.h.size(); ++e) {
          const std::complex<double> tau =
              std::polar(1.0, tilts[k].x() * pt.dx[e] + tilts[k].y() * pt.dy[e]) * expm1i(sigma * k0 * a * pt.h[e]);
          buf[pt.dy[e] + static_cast<std::size_t>(n) * pt.dx[e]] = cfloat(tau);
          tpl[ip].kappa[sg][k].push_back(cfloat(tau * std::polar(1.0, wfs.ramp_phase_rad(pt.dy[e], pt.dx[e]))));
        }
        wfs.apply_optics(buf);
        tpl[ip].r[sg][k] = unroll(buf, n, zlo, w);
      }
    }
    report_progress(progress, "imat (templates)", 0.5 + 0.5 * (ip + 1) / patterns.size());
  }

  // Valid row range per subaperture column (rows between the first and last valid subaperture).
  const auto& valid = wfs.valid_subapertures();
  std::vector<int> row_lo(ns, 0), row_hi(ns, 0);
  for (int bx = 0; bx < ns; ++bx) {
    int lo = ns, hi = -1;
    for (int by = 0; by < ns; ++by)
      if (valid(by, bx)) {
        lo = std::min(lo, by);
        hi = std::max(hi, by);
      }
    row_lo[bx] = lo;
    row_hi[bx] = hi + 1;
  }
  const double scale = wfs.photons_per_unit_intensity();
  const double centre = l.centre();
  int n_edge = 0;
  long n_entries = 0;
  for (const auto& s : supports) {
    n_edge += s.edge_entries.empty() ? 0 : 1;
    n_entries += static_cast<long>(s.edge_entries.size());
  }
  if (report) {
    report->n_patterns = static_cast<int>(patterns.size());
    report->n_edge_actuators = n_edge;
    report->n_edge_entries = n_entries;
    report->time_setup_s = setup_timer.elapsed_s();
  }

  Timer column_timer;
  Eigen::MatrixXd v2s(wfs.n_signals(), static_cast<Eigen::Index>(actuators.size()));
  const wfs::PyramidWfs& cwfs = wfs;
  const Eigen::ArrayXXd& i0 = wfs.reference_image();
  const std::size_t face = static_cast<std::size_t>(ns) * ns;

  // acc[sg] (4 faces x ns x ns, binned) -> v2s(:, col) = (s(I0 + acc+) - s(I0 + acc-)) / 2a.
  auto finish = [&](int col, const std::vector<float> (&acc)[2]) {
    Eigen::VectorXd sig[2];
    for (int sg = 0; sg < 2; ++sg) {
      Eigen::ArrayXXd image = i0;
      for (int q = 0; q < kFaces; ++q) {
        const int r0 = wfs::kQuadrantSignY[q] > 0 ? ns : 0, c0 = wfs::kQuadrantSignX[q] > 0 ? ns : 0;
        for (int bx = 0; bx < ns; ++bx)
          for (int by = 0; by < ns; ++by)
            image(r0 + by, c0 + bx) += scale * acc[sg][q * face + static_cast<std::size_t>(ns) * bx + by];
      }
      sig[sg] = cwfs.signals(image);
    }
    v2s.col(col) = (sig[0] - sig[1]) / (2.0 * a);
  };

  if (brute) {
    // One actuator at a time: the brute force shares the WFS's FFT plans.
    parallel_for(static_cast<int>(actuators.size()), 1, progress, "imat (brute force)", [&](int col) {
      const Support& s = supports[col];
      const Pattern& pt = patterns[s.pattern];
      std::vector<float> acc[2] = {std::vector<float>(kFaces * face, 0.0f), std::vector<float>(kFaces * face, 0.0f)};
      std::vector<float> t(np);
      for (int k = 0; k < n_mod; ++k) {
        const float wk = static_cast<float>(weights[k]);
        const Planes& e0k = e0[k];
        for (int sg = 0; sg < 2; ++sg) {
          // dE_jk(q) = A(q) exp(i alpha_k . (q - C)) (exp(i sigma k0 a h(q)) - 1), full FFT pair.
          const double sigma = sg == 0 ? 1.0 : -1.0;
          std::fill(buf, buf + nn, cfloat(0.0f, 0.0f));
          for (std::size_t e = 0; e < pt.h.size(); ++e) {
            const int iy = s.corner_y + pt.dy[e], ix = s.corner_x + pt.dx[e];
            buf[(o + iy) + static_cast<std::size_t>(n) * (o + ix)] = cfloat(
                wfs.pupil()(iy, ix) * std::polar(1.0, tilts[k].x() * (ix - c) + tilts[k].y() * (iy - c)) *
                expm1i(sigma * k0 * a * pt.h[e]));
          }
          wfs.apply_optics(buf);
          for (int q = 0; q < kFaces; ++q)
            for (int bx = 0; bx < ns; ++bx) {
              if (row_hi[bx] <= row_lo[bx]) continue;
              const int rows = row_hi[bx] - row_lo[bx], len = rows * p;
              const int ya = l.image_y0[q] + row_lo[bx] * p;
              float* av = acc[sg].data() + q * face + static_cast<std::size_t>(ns) * bx + row_lo[bx];
              for (int cx = bx * p; cx < (bx + 1) * p; ++cx) {
                const int xa = l.image_x0[q] + cx;
                const std::size_t eoff = (ya - xlo) + boxx * (xa - xlo);
                const cfloat* dv = buf + ya + static_cast<std::size_t>(n) * xa;
                // dI = 2 Re(conj(E0) dF) + |dF|^2
                for (int i = 0; i < len; ++i)
                  t[i] = 2.0f * (e0k.re[eoff + i] * dv[i].real() + e0k.im[eoff + i] * dv[i].imag()) + std::norm(dv[i]);
                for (int r = 0; r < rows; ++r) {
                  float sum = 0.0f;
                  for (int j = 0; j < p; ++j) sum += t[r * p + j];
                  av[r] += wk * sum;
                }
              }
            }
        }
      }
      finish(col, acc);
    });
    if (report) report->time_columns_s = column_timer.elapsed_s();
    return v2s;
  }

  // Fast method, on blocks of up to kBlock actuators of the same template that follow each other in
  // the requested order (VDM order: neighbours along y, whose windows of E0_k, R_sk and g overlap).
  // Loop order per block: face, subaperture column, pixel column, modulation point, actuator, so the
  // pixel column of E0_k and R_sk read from memory is reused from L1 by the whole block, the edge
  // pixels' g(x - Q - u) (a few kB) by the 2 n_mod (sign, modulation) pairs, and both signs share
  // every load. The weighted intensity changes of the p pixel columns of a subaperture column are
  // summed per pixel, then binned once.
  std::vector<int> block_start;
  for (int col = 0; col < static_cast<int>(actuators.size()); ++col) {
    const bool joins = !block_start.empty() && col - block_start.back() < kBlock &&
                       supports[col].pattern == supports[col - 1].pattern &&
                       supports[col].corner_x == supports[col - 1].corner_x;
    if (!joins) block_start.push_back(col);
  }
  block_start.push_back(static_cast<int>(actuators.size()));
  const int n_blocks = static_cast<int>(block_start.size()) - 1;
  if (report) report->n_blocks = n_blocks;
  const int len_max = ns * p;

  parallel_for(n_blocks, resolve_threads(n_threads), progress, "imat (fast)", [&](int blk) {
    const int first = block_start[blk], nb = block_start[blk + 1] - first;
    const Pattern& pt = patterns[supports[first].pattern];
    const Templates& tp = tpl[supports[first].pattern];
    std::vector<float> wk(n_mod);
    for (int k = 0; k < n_mod; ++k) wk[k] = static_cast<float>(weights[k]);
    std::vector<Column> cols(nb);
    for (int b = 0; b < nb; ++b) {
      const Support& s = supports[first + b];
      Column& c = cols[b];
      c.qx = o + s.corner_x;  // array corner Q
      c.qy = o + s.corner_y;
      c.ne = static_cast<int>(s.edge_entries.size());
      c.acc[0].assign(kFaces * face, 0.0f);
      c.acc[1].assign(kFaces * face, 0.0f);
      c.colp.resize(len_max);
      c.colm.resize(len_max);
      c.cr.resize(n_mod);
      c.ci.resize(n_mod);
      c.ce.resize(static_cast<std::size_t>(n_mod) * c.ne * 4);
      c.gshift.resize(c.ne);
      for (int e = 0; e < c.ne; ++e)
        c.gshift[e] = -static_cast<std::ptrdiff_t>(pt.dy[s.edge_entries[e]]) -
                      static_cast<std::ptrdiff_t>(w) * pt.dx[s.edge_entries[e]];
      for (int k = 0; k < n_mod; ++k) {
        // ph_k = exp(i (alpha_k . (Q - C) + ramp(Q)))
        const double phase =
            tilts[k].x() * (c.qx - centre) + tilts[k].y() * (c.qy - centre) + cwfs.ramp_phase_rad(c.qy, c.qx);
        c.cr[k] = static_cast<float>(2.0 * weights[k] * std::cos(phase));
        c.ci[k] = static_cast<float>(2.0 * weights[k] * std::sin(phase));
        // c'_{k,sigma,e} = (A_e - 1) kappa_{sigma,k}(u_e)
        for (int e = 0; e < c.ne; ++e) {
          const float da = static_cast<float>(s.edge_amplitude[e] - 1.0);
          const cfloat kp = da * tp.kappa[0][k][s.edge_entries[e]], km = da * tp.kappa[1][k][s.edge_entries[e]];
          float* cv = c.ce.data() + (static_cast<std::size_t>(k) * c.ne + e) * 4;
          cv[0] = kp.real();
          cv[1] = kp.imag();
          cv[2] = km.real();
          cv[3] = km.imag();
        }
      }
    }
    std::vector<float> dpr(len_max), dpi(len_max), dmr(len_max), dmi(len_max);
    FastInputs in;
    in.n_mod = n_mod;
    in.ns = ns;
    in.p = p;
    in.xlo = xlo;
    in.zlo = zlo;
    in.box = boxx;
    in.w = ww;
    in.image_x0 = l.image_x0;
    in.image_y0 = l.image_y0;
    in.row_lo = row_lo.data();
    in.row_hi = row_hi.data();
    in.wk = wk.data();
    in.e0 = &e0;
    in.g = &g;
    in.tp = &tp;
    accumulate_block(in, cols.data(), nb, dpr.data(), dpi.data(), dmr.data(), dmi.data());
    for (int b = 0; b < nb; ++b) finish(first + b, cols[b].acc);
  });
  if (report) report->time_columns_s = column_timer.elapsed_s();
  return v2s;
}

}  // namespace

std::string_view to_string(ImMethod m) { return enum_to_string(m, kMethodNames); }
bool parse(std::string_view text, ImMethod& out) { return enum_parse(text, out, kMethodNames); }
std::vector<std::string_view> enum_names(ImMethod) { return enum_names_of(kMethodNames); }
std::string_view to_string(CalibrationPupil p) { return enum_to_string(p, kPupilNames); }
bool parse(std::string_view text, CalibrationPupil& out) { return enum_parse(text, out, kPupilNames); }
std::vector<std::string_view> enum_names(CalibrationPupil) { return enum_names_of(kPupilNames); }

geometry::Map calibration_pupil(const geometry::PupilOptions& pupil, const geometry::WfsGrid& grid,
                                const ImOptions& options) {
  if (options.pupil == CalibrationPupil::kTable) {
    geometry::PupilOptions pupil0 = pupil;
    pupil0.rotation_deg = 0.0;
    const geometry::SquareGrid g = grid.pupil_grid();
    return table_union_pupil(pupil0, g, detect_symmetry(pupil0, g, {}));
  }
  const geometry::ElPupil el = geometry::ElPupil(pupil).rotated(options.rotation_deg);
  return options.pupil == CalibrationPupil::kEnvelope ? el.sample_envelope(grid.pupil_grid())
                                                       : el.sample(grid.pupil_grid());
}

ImColumns interaction_columns(wfs::PyramidWfs& wfs, const dm::VirtualDm& vdm, const std::vector<int>& actuators,
                              ImMethod method, int n_threads, const ProgressFn& progress) {
  ImOptions options;
  options.method = method;
  options.n_threads = std::max(n_threads, 0);  // as before: any n <= 0 means all cores
  return interaction_columns(wfs, vdm, actuators, options, progress);
}

ImColumns interaction_columns(wfs::PyramidWfs& wfs, const dm::VirtualDm& vdm, const std::vector<int>& actuators,
                              const ImOptions& options, const ProgressFn& progress) {
  Problems problems;
  options.validate(problems, "calibration");
  problems.throw_if_any("calibration options");
  const ImMethod method = options.method;
  if (vdm.pupil_grid().n != wfs.layout().n_pupil)
    throw DimensionMismatch(expected_got("VDM pupil grid", std::to_string(wfs.layout().n_pupil) + " pixels per side",
                                         std::to_string(vdm.pupil_grid().n),
                                         "build the VDM and the WFS on the same WfsGrid"));
  for (int j : actuators)
    if (j < 0 || j >= vdm.n_valid())
      throw InvalidArgument(expected_got("actuator index", "in [0, " + std::to_string(vdm.n_valid()) + ")", std::to_string(j)));
  if (!(vdm.options().push_amplitude_m > 0.0))
    throw InvalidArgument(expected_got("vdm.push_amplitude_m", "> 0", std::to_string(vdm.options().push_amplitude_m)));
  Timer timer;
  ImColumns out;
  ImReport& r = out.report;
  r.method = std::string(to_string(method));
  out.v2s = actuators.empty() ? Eigen::MatrixXd(wfs.n_signals(), 0)
                              : push_pull_columns(wfs, vdm, actuators, method == ImMethod::kBrute, options.n_threads,
                                                  options.edge_tolerance, progress, &r);
  r.n_valid_actuators = static_cast<int>(actuators.size());
  r.n_kept = r.n_valid_actuators;
  r.n_signals = wfs.n_signals();
  r.n_valid_subapertures = wfs.n_valid_subapertures();
  r.wall_time_s = timer.elapsed_s();
  r.status = Status::kSuccess;
  return out;
}

ImResult compute_interaction_matrix(wfs::PyramidWfs& wfs, const dm::VirtualDm& vdm, const ImOptions& options,
                                    const ProgressFn& progress) {
  Problems problems;
  options.validate(problems, "calibration");
  problems.throw_if_any("calibration options");
  Timer timer;
  ImResult result;
  std::vector<int> all(vdm.n_valid());
  for (int j = 0; j < vdm.n_valid(); ++j) all[j] = j;
  ImColumns columns = interaction_columns(wfs, vdm, all, options, progress);
  result.report = std::move(columns.report);
  const Eigen::MatrixXd& full = columns.v2s;
  result.column_norms = full.colwise().norm().transpose();
  std::vector<double> sorted(result.column_norms.data(), result.column_norms.data() + result.column_norms.size());
  double median = 0.0;
  if (!sorted.empty()) {
    std::sort(sorted.begin(), sorted.end());
    const std::size_t m = sorted.size();
    median = m % 2 ? sorted[m / 2] : 0.5 * (sorted[m / 2 - 1] + sorted[m / 2]);
  }
  for (int j = 0; j < vdm.n_valid(); ++j)
    if (result.column_norms[j] >= options.norm_threshold * median) result.kept.push_back(j);
  result.v2s.resize(full.rows(), static_cast<Eigen::Index>(result.kept.size()));
  for (std::size_t c = 0; c < result.kept.size(); ++c) result.v2s.col(static_cast<Eigen::Index>(c)) = full.col(result.kept[c]);
  result.reference = wfs.reference_signals();
  auto& r = result.report;
  r.n_valid_actuators = vdm.n_valid();
  r.n_kept = static_cast<int>(result.kept.size());
  r.n_signals = wfs.n_signals();
  r.n_valid_subapertures = wfs.n_valid_subapertures();
  r.median_column_norm = median;
  r.wall_time_s = timer.elapsed_s();
  r.status = Status::kSuccess;
  r.message = std::to_string(r.n_kept) + " of " + std::to_string(r.n_valid_actuators) + " actuators kept";
  return result;
}

}  // namespace srtc::calibration
