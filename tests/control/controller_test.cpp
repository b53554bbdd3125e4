// Tests of control/controller.hpp: the PI difference equation with delay, leakage, anti-windup
// with the CCS echo, allocation-free real-time path.
#include "srtc/control/controller.hpp"

#include <gtest/gtest.h>
#include <malloc.h>

#include <cmath>
#include <cstdlib>
#include <limits>
#include <vector>

#include "testing/allocation_counter.hpp"
#include "srtc/control/ccs.hpp"
#include "srtc/core/error.hpp"

namespace srtc::control {
namespace {

/// The controller runs in float: a recursion of k frames accumulates ~k float roundings of
/// values of order max|c|.
double float_tolerance(int frames, double scale) {
  return 4.0 * frames * std::numeric_limits<float>::epsilon() * scale;
}

/// Independent double-precision reference of one mode: c_k = gamma c_{k-1} + (gI + gP) e_k -
/// gP e_{k-1}; y_k = (1 - f) c_{k-n} + f c_{k-n-1} (zero before frame 0).
struct Reference {
  std::vector<double> c, y;
};
Reference reference(const std::vector<double>& e, double gp, double gi, double gamma, double delay) {
  const int n = static_cast<int>(std::floor(delay));
  const double f = delay - n;
  Reference r;
  const auto at = [&](int k) { return k < 0 ? 0.0 : r.c[static_cast<std::size_t>(k)]; };
  for (std::size_t k = 0; k < e.size(); ++k) {
    const double prev_e = k ? e[k - 1] : 0.0;
    r.c.push_back(gamma * at(int(k) - 1) + (gi + gp) * e[k] - gp * prev_e);
    r.y.push_back((1 - f) * at(int(k) - n) + f * at(int(k) - n - 1));
  }
  return r;
}

ControllerOptions three_mode_options() {
  ControllerOptions o;
  o.leakage = 0.99;
  o.tt_modes = {0};
  o.delay_frames = 1.1;
  return o;
}

TEST(ModalController, StepResponseWithDelayMatchesTheDifferenceEquation) {
  ModalController ctl(three_mode_options());
  ctl.prepare(2);
  const int frames = 60;
  std::vector<double> e(frames, 1.0);  // unit step of the modal error at frame 0
  const auto tt = reference(e, 0.3, 0.29, 0.99, 1.1);
  const auto ho = reference(e, 0.0, 0.45, 0.99, 1.1);
  for (int k = 0; k < frames; ++k) {
    const Eigen::VectorXf& c = ctl.step(Eigen::VectorXf::Constant(2, 1.0f));
    EXPECT_NEAR(c(0), tt.c[k], float_tolerance(k + 1, 30));
    EXPECT_NEAR(c(1), ho.c[k], float_tolerance(k + 1, 30));
    EXPECT_NEAR(ctl.mirror_command()(0), tt.y[k], float_tolerance(k + 1, 30));
    EXPECT_NEAR(ctl.mirror_command()(1), ho.y[k], float_tolerance(k + 1, 30));
    // Closed form of the step response: c_k = gI (1 - gamma^(k+1)) / (1 - gamma) + gP gamma^k.
    const double closed = 0.29 * (1 - std::pow(0.99, k + 1)) / (1 - 0.99) + 0.3 * std::pow(0.99, k);
    EXPECT_NEAR(c(0), closed, float_tolerance(k + 1, 30));
  }
  // The delay: y_1 = 0.9 c_0 (nothing before), y_0 = 0.
  ModalController fresh(three_mode_options());
  fresh.prepare(2);
  fresh.step(Eigen::VectorXf::Ones(2));
  EXPECT_EQ(fresh.mirror_command()(0), 0.0f);
  const float c0 = fresh.state()(0);
  fresh.step(Eigen::VectorXf::Ones(2));
  EXPECT_NEAR(fresh.mirror_command()(0), 0.9f * c0, 4 * std::numeric_limits<float>::epsilon());
}

TEST(ModalController, ClosedLoopMatchesTheReferenceAndTheStaticError) {
  // Loop on a static aberration d: the exposure of frame k sees e_k = d - y_{k-1}.
  ControllerOptions o;
  o.leakage = 0.999;
  o.tt_modes = {0};
  ModalController ctl(o);
  ctl.prepare(2);
  const double d = 2.0;
  const int frames = 4000;
  double c_prev = 0, c_prev2 = 0, y_prev = 0;  // reference of the HO mode in double
  for (int k = 0; k < frames; ++k) {
    const Eigen::VectorXf e = (d - ctl.mirror_command().array()).matrix();
    const double e_ref = d - y_prev;
    ASSERT_NEAR(e(1), e_ref, 1e-4);
    ctl.step(e);
    const double c = 0.999 * c_prev + 0.45 * e_ref;
    y_prev = 0.9 * c_prev + 0.1 * c_prev2;  // y_k = 0.9 c_{k-1} + 0.1 c_{k-2}, seen by frame k+1
    c_prev2 = c_prev;
    c_prev = c;
  }
  // Static error of a leaky integrator: y = gI d / (1 - gamma + gI) for both modes (the P term
  // vanishes at rest).
  for (int j : {0, 1}) {
    const double gi = j == 0 ? 0.29 : 0.45;
    EXPECT_NEAR(ctl.mirror_command()(j), gi * d / (1 - 0.999 + gi), 1e-4 * d) << "mode " << j;
  }
}

TEST(ModalController, LeakageDecaysGeometrically) {
  ControllerOptions o = three_mode_options();
  o.leakage = 0.95;
  ModalController ctl(o);
  ctl.prepare(2);
  const Eigen::VectorXf pulse = Eigen::VectorXf::Constant(2, 1.0f);
  const Eigen::VectorXf zero = Eigen::VectorXf::Zero(2);
  ctl.step(pulse);
  const double tt1 = 0.95 * (0.29 + 0.3) - 0.3;  // c_1 of the TT mode: the P term takes its kick back
  for (int k = 1; k < 80; ++k) {
    const Eigen::VectorXf& c = ctl.step(zero);
    EXPECT_NEAR(c(1), 0.45 * std::pow(0.95, k), float_tolerance(k, 1));
    EXPECT_NEAR(c(0), tt1 * std::pow(0.95, k - 1), float_tolerance(k, 1));
  }
  EXPECT_LT(std::abs(ctl.state()(1)), 0.45 * 0.02);  // 0.95^80 ~ 1.7 %
}

// Per-mode leakage: each listed mode decays with its own gamma_j, the rest with `leakage`; with
// an empty list the recursion is bit-identical to the scalar one. Against a mode that the sensor
// reads with a small NEGATIVE gain (e = -G a + d, G = -0.02: the petal channel about a running
// residual), a pure integrator runs away geometrically, (1 + gI |G|)^k, while a leakage with
// 1 - gamma > gI |G| holds it at the static value gI d / (1 - gamma + gI G).
TEST(ModalController, PerModeLeakageHoldsAModeTheSensorReadsWithTheWrongSign) {
  ControllerOptions o = three_mode_options();
  o.leakage = 0.999;
  o.tt_modes = {};
  o.leakage_per_mode = {0.98, 0.9};
  ModalController ctl(o);
  ctl.prepare(3);
  EXPECT_FLOAT_EQ(ctl.leakage()(0), 0.98f);
  EXPECT_FLOAT_EQ(ctl.leakage()(1), 0.9f);
  EXPECT_FLOAT_EQ(ctl.leakage()(2), 0.999f);
  ctl.step(Eigen::VectorXf::Constant(3, 1.0f));
  for (int k = 1; k < 60; ++k) {
    const Eigen::VectorXf& c = ctl.step(Eigen::VectorXf::Zero(3));
    EXPECT_NEAR(c(0), 0.45 * std::pow(0.98, k), float_tolerance(k, 1));
    EXPECT_NEAR(c(1), 0.45 * std::pow(0.9, k), float_tolerance(k, 1));
    EXPECT_NEAR(c(2), 0.45 * std::pow(0.999, k), float_tolerance(k, 1));
  }

  // Empty list: bit-identical to the scalar leakage.
  ControllerOptions scalar = three_mode_options();
  ControllerOptions listed = scalar;
  listed.leakage_per_mode = {scalar.leakage, scalar.leakage};
  ModalController a(scalar), b(listed);
  a.prepare(3);
  b.prepare(3);
  for (int k = 0; k < 50; ++k) {
    const Eigen::VectorXf e = Eigen::VectorXf::Constant(3, std::sin(0.3f * k));
    EXPECT_EQ(a.step(e), b.step(e)) << k;
  }

  // The wrong-sign mode: e_k = -G y_k + d with the delayed mirror command y_k, G = -0.02.
  auto run = [](double gamma) {
    ControllerOptions w;
    w.tt_modes = {};
    w.leakage = gamma;
    ModalController m(w);
    m.prepare(1);
    const double G = -0.02, d = 1.0;
    double c = 0;
    for (int k = 0; k < 3000; ++k) c = m.step(Eigen::VectorXf::Constant(1, static_cast<float>(-G * m.mirror_command()(0) + d)))(0);
    return c;
  };
  EXPECT_GT(run(1.0), 1e6);     // (1 + 0.45 x 0.02)^3000 ~ 5e11: runs away
  EXPECT_GT(run(0.999), 1e4);   // 1 - gamma = 0.001 < 0.009: still runs away
  const double held = run(0.98);  // 0.02 > 0.009: held at gI d / (1 - gamma + gI G)
  EXPECT_NEAR(held, 0.45 / (0.02 - 0.45 * 0.02), 1e-3 * 0.45 / 0.011);

  ControllerOptions bad;
  bad.leakage_per_mode = {0.9, 1.5, 0.0};
  Problems p;
  bad.validate(p, "controller");
  EXPECT_EQ(p.size(), 2u) << p.to_string();
  EXPECT_NE(p.to_string().find("controller.leakage_per_mode[1]"), std::string::npos) << p.to_string();
  ControllerOptions too_long;
  too_long.leakage_per_mode = {0.9, 0.9, 0.9};
  ModalController t(too_long);
  EXPECT_THROW(t.prepare(2), InvalidArgument);
}

TEST(ModalController, IntegerAndZeroDelays) {
  for (double delay : {0.0, 2.0, 2.5}) {
    ControllerOptions o = three_mode_options();
    o.delay_frames = delay;
    ModalController ctl(o);
    ctl.prepare(1);
    std::vector<double> e;
    for (int k = 0; k < 12; ++k) e.push_back(std::sin(0.7 * k));
    const auto r = reference(e, 0.3, 0.29, 0.99, delay);
    for (int k = 0; k < 12; ++k) {
      ctl.step(Eigen::VectorXf::Constant(1, static_cast<float>(e[k])));
      EXPECT_NEAR(ctl.mirror_command()(0), r.y[k], float_tolerance(k + 1, 5)) << "delay " << delay;
    }
  }
}

TEST(ModalController, PerModeGainsOverrideTtAndHo) {
  ControllerOptions o;
  o.gain_p_per_mode = {0.1, 0.2, 0.3};
  o.gain_i_per_mode = {0.4, 0.5, 0.6};
  ModalController ctl(o);
  ctl.prepare(3);
  EXPECT_FLOAT_EQ(ctl.gain_p()(2), 0.3f);
  EXPECT_FLOAT_EQ(ctl.gain_i()(0), 0.4f);
  ModalController defaults;  // basis order: 6 petal pistons, tip (6), tilt (7), KL modes
  defaults.prepare(10);
  EXPECT_FLOAT_EQ(defaults.gain_p()(6), 0.3f);   // TT
  EXPECT_FLOAT_EQ(defaults.gain_i()(7), 0.29f);  // TT
  EXPECT_FLOAT_EQ(defaults.gain_p()(2), 0.0f);   // HO (petal)
  EXPECT_FLOAT_EQ(defaults.gain_i()(8), 0.45f);  // HO (KL)
  EXPECT_THROW(ctl.prepare(4), InvalidArgument);   // 3 per-mode gains for 4 modes
  ControllerOptions bad_tt;
  bad_tt.tt_modes = {0, 5};
  ModalController tt(bad_tt);
  EXPECT_THROW(tt.prepare(3), InvalidArgument);
  EXPECT_THROW(defaults.set_gains(Eigen::VectorXf::Ones(3), Eigen::VectorXf::Ones(4)), DimensionMismatch);
}

TEST(ControllerOptions, EveryViolationIsListed) {
  ControllerOptions o;
  o.leakage = 1.5;
  o.ho_gain_i = -0.1;
  o.delay_frames = 40;
  o.tt_modes = {1, 1};
  Problems p;
  o.validate(p, "controller");
  EXPECT_EQ(p.size(), 4u) << p.to_string();
  EXPECT_NE(p.to_string().find("controller.leakage"), std::string::npos);
  EXPECT_NE(p.to_string().find("controller.delay_frames"), std::string::npos);
  EXPECT_THROW(ModalController{o}, ConfigError);
  Problems ok;
  ControllerOptions{}.validate(ok, "controller");
  EXPECT_TRUE(ok.empty());
}

/// One mode on one actuator (1 um per unit coefficient), no stiffness: the CCS clips by the gap
/// (30 units). A constant error of 10 units per frame drives the integrator into the limit.
struct ClippingLoop {
  Ccs ccs;
  ModalController ctl;
  Eigen::VectorXf applied = Eigen::VectorXf::Zero(1);
  ClippingLoop(bool anti_windup) : ctl([&] {
    ControllerOptions o;
    o.anti_windup = anti_windup;
    o.tt_modes = {};
    return o;
  }()) {
    ccs.prepare(Eigen::MatrixXf::Constant(1, 1, 1e-6f), Eigen::SparseMatrix<double>(1, 1), 1e-3);
    ctl.prepare(1);
  }
  float frame(float error) {
    const Eigen::VectorXf& c = ctl.step(Eigen::VectorXf::Constant(1, error));
    ccs.apply(c, applied);
    ctl.accept(applied);
    return c(0);
  }
};

TEST(ModalController, AntiWindupLimitsTheIntegratorWhenTheCcsClips) {
  const float limit = 30.0f;  // gap / (1 um per unit)
  ClippingLoop with(true), without(false);
  float request_with = 0, request_without = 0;
  for (int k = 0; k < 300; ++k) {
    request_with = with.frame(10.0f);
    request_without = without.frame(10.0f);
    EXPECT_LE(with.applied(0), limit);
    EXPECT_LE(without.applied(0), limit);
  }
  // With the echo the request never exceeds gamma * limit + gI e; without, it winds up towards
  // gI e / (1 - gamma) = 4500.
  EXPECT_LE(request_with, 0.999f * limit + 0.45f * 10.0f + 1e-3f);
  EXPECT_GT(request_without, 10 * limit);
  EXPECT_NEAR(with.ctl.state()(0), limit, 1e-3f);
  // Reversing the error: the anti-windup loop leaves the limit at once, the other stays stuck.
  with.frame(-10.0f);
  without.frame(-10.0f);
  EXPECT_LT(with.applied(0), limit - 4.0f);
  EXPECT_NEAR(without.applied(0), limit, 1e-3f);
  // The mirror receives the applied commands through the delay line.
  EXPECT_LE(with.ctl.mirror_command()(0), limit);
}

TEST(ModalController, RealTimePathDoesNotAllocate) {
  SRTC_REQUIRE_ALLOCATION_COUNTER();
  const int n_modes = 300, n_act = 200;
  Eigen::MatrixXf m2c = Eigen::MatrixXf::Random(n_act, n_modes) * 1e-7f;
  Eigen::SparseMatrix<double> k(n_act, n_act);
  k.setIdentity();
  Ccs ccs;
  ccs.prepare(m2c, k, 1e-3);
  ModalController ctl;
  ctl.prepare(n_modes);
  Eigen::VectorXf e = Eigen::VectorXf::Random(n_modes), applied(n_modes);
  srtc::testing::AllocationWindow window;
  for (int i = 0; i < 100; ++i) {
    const Eigen::VectorXf& c = ctl.step(e);
    ccs.apply(c, applied);
    ctl.accept(applied);
  }
  const long n = window.close();
  EXPECT_EQ(n, 0);
  // The counter does count: an Eigen allocation inside a window is seen.
  srtc::testing::AllocationWindow check;
  Eigen::VectorXf tmp(1000);
  tmp.setZero();
  EXPECT_GE(check.close(), 1);
}

}  // namespace
}  // namespace srtc::control
