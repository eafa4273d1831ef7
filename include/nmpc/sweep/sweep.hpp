// Sweeps (`nmpc sweep`): the comparison of method x solver pairs over many initial states and
// plant parameters ([sweep] in a scenario file), on every core and on MPI ranks, resumable.
//
//     Scenario s = load_scenario("vdp_sweep.toml");        // with a [sweep] table
//     SweepRun run(s, "out/sweep");                         // refuses an out/ of another scenario
//     run_sweep_locally(run, 2);                            // cases on 2 worker processes
//     run.finish();                                         // cases.csv, report.md, figures
//
// A case is one initial state (and one draw of the plant parameters); each case runs every pair.
// Everything about a case is a function of its id and the scenario (a per-case generator seeded
// from the sweep's seed and the id), so its row is the same whichever process runs it, in any
// order. A finished case is stored as DIR/cases/<id>.csv, written under another name and renamed
// into place: a sweep stopped at any moment leaves only whole cases, and a restart runs only the
// missing ones. DIR/sweep.json records the scenario's digest; another scenario is refused.
#pragma once

#include "nmpc/scenario/scenario.hpp"

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

namespace nmpc {

/// One case: its id, initial state and drawn plant parameters (in SweepSpec order).
struct SweepCase {
  long long id = 0;
  Vector x0;
  std::vector<double> parameters;
};

class SweepRun {
 public:
  /// Checks the scenario (a [sweep] table, every pair constructible) and DIR: a DIR of another
  /// scenario is refused with ScenarioError. Creates DIR/sweep.json and DIR/cases/.
  /// With `owns_out` false (an MPI rank other than 0) DIR is neither checked nor written: such a
  /// run only runs cases.
  SweepRun(const Scenario& scenario, std::filesystem::path out, bool owns_out = true);

  const Scenario& scenario() const { return scenario_; }
  const std::vector<std::pair<Method, SolverKind>>& pairs() const { return pairs_; }
  long long cases() const { return cases_; }

  /// The case with this id (0 <= id < cases()).
  SweepCase make_case(long long id) const;
  /// Runs every pair on the case: its rows of cases.csv (one per pair, each ending in '\n').
  std::string run_case(long long id) const;
  /// Stores a finished case's rows (atomically); false if they could not be written.
  bool store(long long id, const std::string& rows) const;
  bool is_done(long long id) const;
  /// The ids not yet stored, in increasing order.
  std::vector<long long> missing() const;

  /// Assembles DIR/cases.csv from every stored case and writes DIR/report.md and the figures.
  /// Throws std::runtime_error if a case is missing.
  void finish() const;

  /// The header of cases.csv.
  std::string header() const;

 private:
  std::filesystem::path case_file(long long id) const;
  Scenario scenario_;
  std::filesystem::path out_;
  std::vector<std::pair<Method, SolverKind>> pairs_;
  long long cases_ = 0;
  Vector scale_;  // of the final error, per state
};

/// Progress of a sweep: cases done (this run) out of the cases to run, seconds elapsed.
using SweepProgress = std::function<void(long long done, long long total, double seconds)>;

/// Runs the missing cases on `jobs` worker processes (1: in this process), reporting progress;
/// each worker claims the next case from a shared counter. A worker that dies loses its one case,
/// which this process then runs. Returns the number of cases run.
long long run_sweep_locally(const SweepRun& run, int jobs, const SweepProgress& progress = {});

/// A progress printer: on a terminal a line rewritten in place, else a line every 10%.
SweepProgress sweep_progress_printer(const std::string& label);

}  // namespace nmpc
