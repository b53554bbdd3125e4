#pragma once
// The processes of a distributed run (the one MPI layer of srtc: angle-table builds, sweeps).
//
// Under an MPI launcher (`mpirun -np N`, Slurm's `srun`) and when srtc was built with Open MPI
// (found by CMake: libopenmpi-dev), world() is MPI_COMM_WORLD: rank() in [0, size()). Otherwise,
// and always when srtc was built without MPI, it is one process (rank 0 of 1) and nothing of MPI
// is touched, so the serial path needs no MPI at run time. Work is split by share(): item i goes
// to rank i mod size (independent items, e.g. table entries, each written by its rank into one
// shared folder).
#include <string>
#include <vector>

namespace srtc::parallel {

class Ranks {
 public:
  /// The world of this process (initialises MPI on first use when launched by an MPI launcher).
  static Ranks& world();
  /// Whether this srtc was built with MPI support.
  static bool built_with_mpi();

  int rank() const { return rank_; }
  int size() const { return size_; }
  bool distributed() const { return size_ > 1; }
  bool root() const { return rank_ == 0; }
  /// The items of [0, n) for this rank: rank, rank + size, ...
  std::vector<int> share(int n) const;
  /// Waits for every rank.
  void barrier() const;
  /// True on every rank when ok is true on every rank (collective: each rank must call it).
  bool all_ok(bool ok) const;
  /// "rank r of n" or "serial", for messages.
  std::string describe() const;

  ~Ranks();
  Ranks(const Ranks&) = delete;
  Ranks& operator=(const Ranks&) = delete;

 private:
  Ranks();
  int rank_ = 0, size_ = 1;
  bool initialised_ = false;
};

}  // namespace srtc::parallel
