// The model/data split of the pyramid WFS: an image does not depend on the number of frame
// workers (bit for bit), the image-region accumulation equals a brute-force binning of the
// full output plane (the same float sums in the same point order), sensors sharing one model
// agree when run at the same time from two threads, and a frame on several workers allocates
// nothing on any thread.
#include <gtest/gtest.h>

#include <memory>
#include <string>
#include <thread>

#include "srtc/core/error.hpp"
#include "srtc/wfs/pyramid_wfs.hpp"
#include "testing/allocation_counter.hpp"
#include "small_pwfs.hpp"

namespace srtc::wfs {
namespace {

/// The small sensor (small_pwfs.hpp: 12 modulation points) with n_threads threads.
PyramidOptions options(int n_threads) { return small_options(n_threads); }
geometry::Map pupil(const PyramidOptions& o) { return small_pupil(o); }

/// A smooth aberration of a few hundred nm (tilt, astigmatism, a ripple).
geometry::Map aberration(int n, double scale) {
  geometry::Map m(n, n);
  for (int ix = 0; ix < n; ++ix)
    for (int iy = 0; iy < n; ++iy) {
      const double x = (ix - 0.5 * n) / n, y = (iy - 0.5 * n) / n;
      m(iy, ix) = scale * (300e-9 * x + 200e-9 * (x * x - y * y) + 80e-9 * std::sin(9.0 * x + 4.0 * y));
    }
  return m;
}

TEST(PyramidModel, ImagesAreBitIdenticalForAnyNumberOfWorkers) {
  const PyramidWfs one(pupil(options(1)), options(1));
  ASSERT_EQ(one.n_workers(), 1);
  ASSERT_EQ(one.model().max_workers(), 4);
  const geometry::Map opd = aberration(one.pupil_grid().n, 1.0);
  const Eigen::ArrayXXd image1 = PyramidWfs(pupil(options(1)), options(1)).detector_image(opd);
  for (int threads : {2, 3, 4, 8}) {
    PyramidWfs w(pupil(options(threads)), options(threads));
    EXPECT_EQ(w.n_workers(), std::min(threads, 4)) << threads << " threads";
    EXPECT_TRUE((w.reference_image() == one.reference_image()).all()) << threads << " threads";
    EXPECT_TRUE((w.reference_signals().array() == one.reference_signals().array()).all()) << threads << " threads";
    for (int frame = 0; frame < 3; ++frame)  // the workers' hand-off, frame after frame
      EXPECT_TRUE((w.detector_image(opd) == image1).all()) << threads << " threads, frame " << frame;
  }
}

TEST(PyramidModel, ImageRegionsEqualTheBinnedFullPlane) {
  // Brute force: the full N x N output plane of all modulation points in one accumulator, the
  // four pupil images cut out of it and binned p x p by hand.
  PyramidWfs w(pupil(options(2)), options(2));
  const auto& l = w.layout();
  for (double scale : {0.0, 1.0, 3.0}) {
    const geometry::Map opd = aberration(l.n_pupil, scale);
    const Eigen::ArrayXXd full = w.full_plane_intensity(opd);
    const Eigen::ArrayXXd image = w.detector_image(opd);
    Eigen::ArrayXXd brute = Eigen::ArrayXXd::Zero(2 * l.n_sub, 2 * l.n_sub);
    for (int q = 0; q < 4; ++q)
      for (int ix = 0; ix < l.n_pupil; ++ix)
        for (int iy = 0; iy < l.n_pupil; ++iy)
          brute((kQuadrantSignY[q] > 0 ? l.n_sub : 0) + iy / l.p, (kQuadrantSignX[q] > 0 ? l.n_sub : 0) + ix / l.p) +=
              full(l.image_y0[q] + iy, l.image_x0[q] + ix);
    // The same float sums in the same point order: only the double binning and photon scaling
    // are done in another order (a few 1e-16; a point order changed by the workers gives ~1e-7).
    EXPECT_LT((image - brute).abs().maxCoeff(), 1e-13 * brute.abs().maxCoeff()) << "scale " << scale;
    EXPECT_GT(brute.sum(), 0.5 * w.photons_per_frame());
  }
}

TEST(PyramidModel, SensorsSharingOneModelRunConcurrentlyAndAgree) {
  const auto model = std::make_shared<const PyramidModel>(pupil(options(1)), options(1), 1);
  PyramidWfs a(model, 2), b(model, 1);
  EXPECT_EQ(a.n_workers(), 2);
  EXPECT_EQ(&a.model(), &b.model());
  const int n = a.pupil_grid().n;
  const geometry::Map opd_a = aberration(n, 1.0), opd_b = aberration(n, -2.0);
  const Eigen::ArrayXXd serial_a = a.detector_image(opd_a), serial_b = b.detector_image(opd_b);
  Eigen::ArrayXXd image_a, image_b;
  bool equal_a = true, equal_b = true;
  std::thread ta([&] {
    for (int r = 0; r < 20; ++r) equal_a = equal_a && (a.detector_image(opd_a) == serial_a).all();
  });
  std::thread tb([&] {
    for (int r = 0; r < 20; ++r) equal_b = equal_b && (b.detector_image(opd_b) == serial_b).all();
  });
  ta.join();
  tb.join();
  EXPECT_TRUE(equal_a);
  EXPECT_TRUE(equal_b);
  EXPECT_FALSE((serial_a == serial_b).all());  // two different wavefronts
  EXPECT_THROW(PyramidWfs(nullptr, 1), InvalidArgument);
  EXPECT_THROW(PyramidWfs(model, 0), InvalidArgument);
}

TEST(PyramidModel, AFrameOnSeveralWorkersAllocatesNothingOnAnyThread) {
  SRTC_REQUIRE_ALLOCATION_COUNTER();
  PyramidWfs w(pupil(options(2)), options(2));  // 2 workers, FFTs on one thread each
  ASSERT_EQ(w.n_workers(), 2);
  const geometry::Map opd = aberration(w.pupil_grid().n, 1.0);
  Eigen::ArrayXXd image;
  Eigen::VectorXd s;
  w.detector_image(opd, image);
  w.signals(image, s);
  srtc::testing::AllocationWindow window(srtc::testing::CountedThreads::kAll);
  for (int frame = 0; frame < 20; ++frame) {
    w.detector_image(opd, image);
    w.signals(image, s);
  }
  const long n = window.close();
  EXPECT_EQ(n, 0) << "heap allocations in 20 frames of a 2-worker PWFS";
}

}  // namespace
}  // namespace srtc::wfs
