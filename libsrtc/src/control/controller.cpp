// Modal PI controller with leakage, fractional delay and anti-windup (see control/controller.hpp).
#include "srtc/control/controller.hpp"

#include <cmath>
#include <set>

#include "srtc/core/error.hpp"

namespace srtc::control {

void ControllerOptions::validate(Problems& p, const std::string& path) const {
  check_min(p, join_path(path, "tt_gain_p"), tt_gain_p, 0.0);
  check_min(p, join_path(path, "tt_gain_i"), tt_gain_i, 0.0);
  check_min(p, join_path(path, "ho_gain_p"), ho_gain_p, 0.0);
  check_min(p, join_path(path, "ho_gain_i"), ho_gain_i, 0.0);
  // gamma > 1 would make the integrator unstable on its own; gamma = 0 is no integrator at all.
  if (!(leakage > 0.0 && leakage <= 1.0))
    p.add(join_path(path, "leakage"), value_text(leakage), "must be in (0, 1]");
  for (std::size_t i = 0; i < leakage_per_mode.size(); ++i)
    if (!(leakage_per_mode[i] > 0.0 && leakage_per_mode[i] <= 1.0))
      p.add(join_path(path, "leakage_per_mode") + "[" + std::to_string(i) + "]", value_text(leakage_per_mode[i]),
            "must be in (0, 1]");
  std::set<int> seen;
  for (std::size_t i = 0; i < tt_modes.size(); ++i) {
    const std::string key = join_path(path, "tt_modes") + "[" + std::to_string(i) + "]";
    if (tt_modes[i] < 0) p.add(key, value_text(tt_modes[i]), "must be >= 0");
    if (!seen.insert(tt_modes[i]).second) p.add(key, value_text(tt_modes[i]), "must not repeat");
  }
  for (std::size_t i = 0; i < gain_p_per_mode.size(); ++i)
    check_min(p, join_path(path, "gain_p_per_mode") + "[" + std::to_string(i) + "]", gain_p_per_mode[i], 0.0);
  for (std::size_t i = 0; i < gain_i_per_mode.size(); ++i)
    check_min(p, join_path(path, "gain_i_per_mode") + "[" + std::to_string(i) + "]", gain_i_per_mode[i], 0.0);
  check_range(p, join_path(path, "delay_frames"), delay_frames, 0.0, kMaxDelayFrames);
}

ModalController::ModalController(ControllerOptions options) : options_(std::move(options)) {
  Problems problems;
  options_.validate(problems, "controller");
  problems.throw_if_any("controller options");
}

void ModalController::prepare(int n_modes) {
  if (n_modes < 1) throw InvalidArgument(expected_got("ModalController::prepare n_modes", ">= 1", std::to_string(n_modes)));
  const auto check_vector = [n_modes](const std::vector<double>& v, const char* name) {
    if (!v.empty() && static_cast<int>(v.size()) != n_modes)
      throw InvalidArgument(expected_got(std::string("controller.") + name, std::to_string(n_modes) + " values (one per mode)",
                                         std::to_string(v.size()), "leave it empty to use the TT/HO gains"));
  };
  check_vector(options_.gain_p_per_mode, "gain_p_per_mode");
  check_vector(options_.gain_i_per_mode, "gain_i_per_mode");
  if (static_cast<int>(options_.leakage_per_mode.size()) > n_modes)
    throw InvalidArgument(expected_got("controller.leakage_per_mode", "at most " + std::to_string(n_modes) + " values (one per mode, from mode 0)",
                                       std::to_string(options_.leakage_per_mode.size())));
  leakage_ = Eigen::VectorXf::Constant(n_modes, static_cast<float>(options_.leakage));
  for (std::size_t j = 0; j < options_.leakage_per_mode.size(); ++j)
    leakage_(static_cast<Eigen::Index>(j)) = static_cast<float>(options_.leakage_per_mode[j]);
  gain_p_ = Eigen::VectorXf::Constant(n_modes, static_cast<float>(options_.ho_gain_p));
  gain_i_ = Eigen::VectorXf::Constant(n_modes, static_cast<float>(options_.ho_gain_i));
  // With both per-mode vectors given the TT/HO gains are not used, nor are the TT indices.
  const bool per_mode = !options_.gain_p_per_mode.empty() && !options_.gain_i_per_mode.empty();
  for (int j : options_.tt_modes) {
    if (per_mode) break;
    if (j >= n_modes)
      throw InvalidArgument(expected_got("controller.tt_modes index", "< " + std::to_string(n_modes), std::to_string(j)));
    gain_p_(j) = static_cast<float>(options_.tt_gain_p);
    gain_i_(j) = static_cast<float>(options_.tt_gain_i);
  }
  for (std::size_t j = 0; j < options_.gain_p_per_mode.size(); ++j) gain_p_(j) = static_cast<float>(options_.gain_p_per_mode[j]);
  for (std::size_t j = 0; j < options_.gain_i_per_mode.size(); ++j) gain_i_(j) = static_cast<float>(options_.gain_i_per_mode[j]);

  delay_whole_ = static_cast<int>(std::floor(options_.delay_frames));
  delay_fraction_ = static_cast<float>(options_.delay_frames - delay_whole_);
  state_.resize(n_modes);
  request_.resize(n_modes);
  last_error_.resize(n_modes);
  mirror_.resize(n_modes);
  // a_k ... a_{k-n-1}: n + 2 commands.
  line_.assign(static_cast<std::size_t>(delay_whole_ + 2), Eigen::VectorXf(n_modes));
  reset();
}

void ModalController::set_gains(const Eigen::Ref<const Eigen::VectorXf>& gain_p,
                                const Eigen::Ref<const Eigen::VectorXf>& gain_i) {
  if (gain_p.size() != n_modes() || gain_i.size() != n_modes())
    throw DimensionMismatch(expected_got("ModalController::set_gains", std::to_string(n_modes()) + " gains each",
                                         std::to_string(gain_p.size()) + " and " + std::to_string(gain_i.size()),
                                         "call prepare() first"));
  gain_p_ = gain_p;
  gain_i_ = gain_i;
}

void ModalController::reset() noexcept {
  state_.setZero();
  request_.setZero();
  last_error_.setZero();
  mirror_.setZero();
  for (auto& v : line_) v.setZero();
  head_ = 0;
  frame_ = 0;
}

const Eigen::VectorXf& ModalController::history(int age) const noexcept {
  const int size = static_cast<int>(line_.size());
  return line_[static_cast<std::size_t>(((head_ - age) % size + size) % size)];
}

void ModalController::update_mirror() noexcept {
  // y_k = (1 - f) a_{k-n} + f a_{k-n-1}
  const float f = delay_fraction_;
  mirror_ = (1.0f - f) * history(delay_whole_) + f * history(delay_whole_ + 1);
}

const Eigen::VectorXf& ModalController::step(const Eigen::Ref<const Eigen::VectorXf>& error) noexcept {
  // c_k = gamma a_{k-1} + (gI + gP) e_k - gP e_{k-1}
  request_.array() = leakage_.array() * state_.array() + (gain_i_.array() + gain_p_.array()) * error.array() -
                     gain_p_.array() * last_error_.array();
  last_error_ = error;
  state_ = request_;  // until accept() says otherwise, the request is what is applied
  head_ = (head_ + 1) % static_cast<int>(line_.size());
  line_[static_cast<std::size_t>(head_)] = request_;
  ++frame_;
  update_mirror();
  return request_;
}

void ModalController::accept(const Eigen::Ref<const Eigen::VectorXf>& applied) noexcept {
  // The applied command goes to the mirror in every case; only the integrator state depends on
  // anti_windup (error deflation: the part of c_k the CCS did not apply is removed from it).
  line_[static_cast<std::size_t>(head_)] = applied;
  if (options_.anti_windup) state_ = applied;
  update_mirror();
}

}  // namespace srtc::control
