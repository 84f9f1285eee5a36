// The evaluation report (paper Table 1, Fig. 4, complexity): Table 1 at one k as Markdown and CSV
// with 95 % intervals and counts, the metrics-against-k figure (one line per method, CI bands, the
// no-filter baseline as a flat line), and the scoring cost against the number N of agents
// (measured time per step and FLOPs) as CSV and PNG. Free functions; thread-safe on distinct files.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "common/eval/metrics.h"
#include "common/eval/scorer.h"

namespace rdar::eval {

// Measured cost of one method at one N.
struct ComplexityPoint {
  std::string method;
  int n = 0;                 // agents present in the scene
  double seconds = 0;        // median wall time of Score() on one scene, s
  double flops = -1;         // FlopsPerScene(n), -1 if unknown
  std::string complexity_class;  // the method registry's class of its kind
};

// One method to time: its label (the `method` of its points), its registry kind and its scorer.
struct TimedMethod {
  std::string label;
  std::string kind;
  RelevanceScorer* scorer = nullptr;
};

// Times every method's scorer on synthetic scenes of spec's sizes with n ∈ ns present agents
// (positions uniform in the agent radius, a straight route and road, seeded), `reps` repetitions
// each after one warm-up; the median time is kept. InvalidArgument for an unknown kind.
Result<std::vector<ComplexityPoint>> MeasureComplexity(const std::vector<TimedMethod>& methods, const scene::SceneSpec& spec,
                                                       const std::vector<int>& ns, int reps, uint64_t seed = 1);

struct ReportInputs {
  std::vector<MethodStats> stats;            // Aggregate() output (Table 1)
  std::vector<MethodStats> curve_stats;      // Fig. 4 and its CSV, if the curves use a subset; empty: stats
  std::vector<ComplexityPoint> complexity;   // may be empty
  std::vector<PairedStat> paired;            // PairedCollisions at table_k; may be empty
  // Method label → registry kind, for the complexity column; a label missing here is looked up as
  // a kind itself (the default labels are the kinds), and has no class when that fails.
  std::map<std::string, std::string> method_kinds;
  int table_k = 10;                          // Table 1's k
  std::string title = "RDAR closed-loop evaluation";
};

// Table 1 rows: every method at table_k, plus no-filter rows (k = kAllAgents). Columns: method,
// episodes, collisions %, off-road %, traffic light %, stop line % (each "p [lo, hi] (count)"),
// comfort, relative progress (mean [lo, hi]), complexity (the registry's class and the measured
// scoring ms/step of the episodes).
Status WriteTable1Markdown(const ReportInputs& in, const std::string& path);
// Same as CSV with one numeric column per value (…_pct, …_lo, …_hi, …_count); its complexity
// column is the class of the Markdown's.
Status WriteTable1Csv(const ReportInputs& in, const std::string& path);
// Table 1 per scenario (a real-city evaluation over several networks: where a method fails):
// for each scenario, in the order of first appearance, the log run (SUMO drives the ego: the
// reference a driving policy is held to) and every method at table_k and k = all, with episodes,
// collision / off-road / traffic-light / stop-line counts (collisions also in %) and the relative
// progress. Markdown.
Status WriteTable1ByScenario(const std::vector<EpisodeRecord>& records, int table_k, const std::string& path);
// The paired comparison alone (in.paired) as CSV.
Status WritePairedCsv(const ReportInputs& in, const std::string& path);
// Fig. 4: one panel per metric against k, one series per method (with CI band); methods with only
// a no-filter row appear as a horizontal line over the k range.
Status WriteMetricsVsK(const ReportInputs& in, const std::string& path);
// All (method, k) rows as CSV (the data behind Fig. 4).
Status WriteAllStatsCsv(const ReportInputs& in, const std::string& path);
// Complexity: time per step (ms) and FLOPs against N, one series per method; and its CSV.
Status WriteComplexityPlot(const std::vector<ComplexityPoint>& points, const std::string& path);
Status WriteComplexityCsv(const std::vector<ComplexityPoint>& points, const std::string& path);

}  // namespace rdar::eval
