// `nmpc sweep`: on one machine with worker processes, or under mpirun across ranks (rank 0 owns
// --out and writes every file; the other ranks run cases and send their rows to it).
#include "runner.hpp"

#include "nmpc/sweep/sweep.hpp"

#include <chrono>
#include <cstdio>
#include <cstring>
#include <memory>
#include <cstdlib>
#include <thread>

#ifdef NMPC_WITH_MPI
#include <mpi.h>
#endif

namespace nmpc::cli {

namespace {

bool launched_by_mpirun() {
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK"})
    if (std::getenv(v) != nullptr) return true;
  return false;
}

void print_summary(const std::string& out, long long ran, long long total) {
  std::printf("sweep: %lld cases run now, %lld in all; %s/cases.csv, %s/report.md\n", ran, total, out.c_str(),
              out.c_str());
}

#ifdef NMPC_WITH_MPI
constexpr int kTagResult = 1, kTagDone = 2;

// Rank 0 stores one message's case: [id as 8 bytes][rows].
void store_message(const SweepRun& run, const std::vector<char>& buffer) {
  long long id = 0;
  std::memcpy(&id, buffer.data(), sizeof id);
  if (!run.store(id, std::string(buffer.begin() + sizeof id, buffer.end())))
    throw std::runtime_error("sweep: cannot write the result of case " + std::to_string(id));
}

// Receives one message if one has arrived (or, with `block`, waits for it): a case's rows, stored
// (counted in `stored`), or a rank's "done" (counted in `done_ranks`). False when nothing came.
bool receive(const SweepRun& run, bool block, int& done_ranks, long long& stored) {
  int flag = 0;
  MPI_Status status;
  if (block)
    MPI_Probe(MPI_ANY_SOURCE, MPI_ANY_TAG, MPI_COMM_WORLD, &status), flag = 1;
  else
    MPI_Iprobe(MPI_ANY_SOURCE, MPI_ANY_TAG, MPI_COMM_WORLD, &flag, &status);
  if (!flag) return false;
  int count = 0;
  MPI_Get_count(&status, MPI_CHAR, &count);
  std::vector<char> buffer(static_cast<size_t>(count));
  MPI_Recv(buffer.data(), count, MPI_CHAR, status.MPI_SOURCE, status.MPI_TAG, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
  if (status.MPI_TAG == kTagDone) {
    ++done_ranks;
  } else {
    store_message(run, buffer);
    ++stored;
  }
  return true;
}

int sweep_mpi(const std::string& path, const std::string& out) {
  MPI_Init(nullptr, nullptr);
  int rank = 0, size = 1;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank);
  MPI_Comm_size(MPI_COMM_WORLD, &size);
  int code = kExitOk;
  try {
    const Scenario s = load_scenario(path);
    // Rank 0 checks --out and lists the missing cases; every rank learns them (or the error).
    std::unique_ptr<SweepRun> run;
    long long status_and_count[2] = {0, 0};
    std::vector<long long> todo;
    if (rank == 0) {
      try {
        run = std::make_unique<SweepRun>(s, out);
        todo = run->missing();
        status_and_count[1] = static_cast<long long>(todo.size());
      } catch (const ScenarioError& e) {
        std::fprintf(stderr, "nmpc: %s\n", e.what());
        status_and_count[0] = kExitBadInput;
      }
    }
    MPI_Bcast(status_and_count, 2, MPI_LONG_LONG, 0, MPI_COMM_WORLD);
    if (status_and_count[0] != 0) {
      MPI_Finalize();
      return static_cast<int>(status_and_count[0]);
    }
    todo.resize(static_cast<size_t>(status_and_count[1]));
    MPI_Bcast(todo.data(), static_cast<int>(todo.size()), MPI_LONG_LONG, 0, MPI_COMM_WORLD);
    if (rank != 0) run = std::make_unique<SweepRun>(s, out, false);

    const auto total = static_cast<long long>(todo.size());
    const auto progress = sweep_progress_printer("[" + s.name + "] sweep on " + std::to_string(size) + " ranks");
    const auto start = std::chrono::steady_clock::now();
    int done_ranks = 0;
    long long stored = 0;  // rank 0: cases stored so far, its own and those received
    for (long long k = rank; k < total; k += size) {
      const long long id = todo[static_cast<size_t>(k)];
      const std::string rows = run->run_case(id);
      if (rank == 0) {
        if (!run->store(id, rows)) throw std::runtime_error("sweep: cannot write the result of case " + std::to_string(id));
        ++stored;
        while (receive(*run, false, done_ranks, stored)) {
        }
        progress(stored, total, std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
      } else {
        std::vector<char> buffer(sizeof id + rows.size());
        std::memcpy(buffer.data(), &id, sizeof id);
        std::memcpy(buffer.data() + sizeof id, rows.data(), rows.size());
        MPI_Send(buffer.data(), static_cast<int>(buffer.size()), MPI_CHAR, 0, kTagResult, MPI_COMM_WORLD);
      }
    }
    if (rank == 0) {
      while (done_ranks < size - 1) receive(*run, true, done_ranks, stored);
      run->finish();
      print_summary(out, total, run->cases());
    } else {
      char nothing = 0;
      MPI_Send(&nothing, 1, MPI_CHAR, 0, kTagDone, MPI_COMM_WORLD);
    }
  } catch (const ScenarioError& e) {
    std::fprintf(stderr, "nmpc: %s\n", e.what());
    code = kExitBadInput;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "nmpc: error: %s\n", e.what());
    code = kExitError;
  }
  if (code != kExitOk) MPI_Abort(MPI_COMM_WORLD, code);
  MPI_Finalize();
  return code;
}
#endif

}  // namespace

int command_sweep(const std::string& path, const std::string& out, int jobs) {
  if (launched_by_mpirun()) {
#ifdef NMPC_WITH_MPI
    return sweep_mpi(path, out);
#else
    std::fprintf(stderr, "nmpc: sweep: started by mpirun, but this nmpc was built without MPI "
                         "(install libopenmpi-dev and rebuild)\n");
    return kExitError;
#endif
  }
  const Scenario s = load_scenario(path);
  SweepRun run(s, out);
  if (jobs <= 0) jobs = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  const long long ran = run_sweep_locally(
      run, jobs, sweep_progress_printer("[" + s.name + "] sweep, " + std::to_string(jobs) + " jobs"));
  run.finish();
  print_summary(out, ran, run.cases());
  return kExitOk;
}

}  // namespace nmpc::cli
