// srtc/parallel/ranks.hpp: MPI when built with it and launched by an MPI launcher, else serial.
#include "srtc/parallel/ranks.hpp"

#include <cstdlib>

#ifdef SRTC_HAVE_MPI
// The C API only (Open MPI would otherwise pull its deprecated C++ bindings into this file).
#define OMPI_SKIP_MPICXX 1
#define MPICH_SKIP_MPICXX 1
#include <mpi.h>
#endif

namespace srtc::parallel {
namespace {

/// Environment variables an MPI launcher (Open MPI's mpirun, PMIx or PMI-2 under Slurm) sets.
bool launched_by_mpi() {
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK", "PMI_SIZE"})
    if (std::getenv(v)) return true;
  return false;
}

}  // namespace

Ranks& Ranks::world() {
  static Ranks w;
  return w;
}

bool Ranks::built_with_mpi() {
#ifdef SRTC_HAVE_MPI
  return true;
#else
  return false;
#endif
}

Ranks::Ranks() {
#ifdef SRTC_HAVE_MPI
  if (launched_by_mpi()) {
    int already = 0;
    MPI_Initialized(&already);
    if (!already) {
      MPI_Init(nullptr, nullptr);
      initialised_ = true;
    }
    MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
    MPI_Comm_size(MPI_COMM_WORLD, &size_);
  }
#endif
}

Ranks::~Ranks() {
#ifdef SRTC_HAVE_MPI
  if (initialised_) {
    int finalised = 0;
    MPI_Finalized(&finalised);
    if (!finalised) MPI_Finalize();
  }
#endif
}

std::vector<int> Ranks::share(int n) const {
  std::vector<int> out;
  for (int i = rank_; i < n; i += size_) out.push_back(i);
  return out;
}

void Ranks::barrier() const {
#ifdef SRTC_HAVE_MPI
  if (size_ > 1) MPI_Barrier(MPI_COMM_WORLD);
#endif
}

bool Ranks::all_ok(bool ok) const {
#ifdef SRTC_HAVE_MPI
  if (size_ > 1) {
    int mine = ok ? 1 : 0, all = 0;
    MPI_Allreduce(&mine, &all, 1, MPI_INT, MPI_LAND, MPI_COMM_WORLD);
    return all != 0;
  }
#endif
  return ok;
}

std::string Ranks::describe() const {
  return size_ > 1 ? "rank " + std::to_string(rank_) + " of " + std::to_string(size_) : std::string("serial");
}

}  // namespace srtc::parallel
