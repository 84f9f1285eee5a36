// Aggregation of evaluation episodes into the metrics of the paper's Table 1, per
// (method, k): every rate with its count and a 95 % Wilson interval, comfort and progress ratio as
// mean ± Student-t 95 % interval, the progress ratio taken against the log run of the same scenario
// and seed. Pure functions on values; thread-safe.
#pragma once

#include <string>
#include <vector>

#include "common/eval/runner.h"

namespace rdar::eval {

struct Interval {
  double value = 0, low = 0, high = 0;
};

// Wilson score interval of successes/n at z (1.96 = 95 %). n = 0 → {0, 0, 1}.
Interval Wilson(int successes, int n, double z = 1.96);
// Two-sided 97.5 % quantile of Student's t with `dof` degrees of freedom (exact table up to 30,
// then the Cornish–Fisher expansion; 1.96 as dof → ∞).
double StudentT975(int dof);
// Mean and 95 % t interval; one value → {v, v, v}; empty → NaNs.
Interval MeanInterval(const std::vector<double>& v);

struct RateStat {
  int count = 0;   // episodes with the event
  Interval rate;   // fraction (0..1)
};

struct MethodStats {
  std::string method;
  int k = kAllAgents;
  int episodes = 0;        // used (not failed)
  int failed = 0;          // simulator errors, excluded
  RateStat collision, off_road, red_light, stop_line;
  Interval comfort;        // 0..1
  Interval progress_ratio; // progress / log progress
  int progress_n = 0;      // episodes with a usable log reference
  int progress_missing = 0;  // episodes whose log run is missing, made < min_log_progress_m, or was ended by its own collision / off-road
  double mean_present = 0;
  double score_ms_per_step = 0;  // mean scorer time per step, ms
};

struct AggregateOptions {
  double min_log_progress_m = 1.0;  // log runs that moved less are no reference (ratio skipped)
  bool log_row = false;             // true: the log runs form a row of their own too (method kLogMethod)
};

// Paired comparison of one method with a reference on the episodes both ran on the same pairs
// (scenario, seed), neither failed: discordant collision counts and the exact two-sided sign test
// (binomial, p = 1/2) on them, and the ratio of the two collision rates on those pairs with its
// 95 % interval (the bar of a method is stated as such a ratio, e.g. ≤ 1.10 × no filter).
struct PairedStat {
  std::string method, reference;
  int k = kAllAgents;            // the method's k (the reference: its row at the same k, or no filter)
  int pairs = 0;                 // pairs both ran
  int both = 0;                  // pairs where both collided
  int method_only = 0;           // pairs where the method collided and the reference did not
  int reference_only = 0;        // the other way round
  double p_value = 1;            // exact sign test on the discordant pairs
  // Collision rate ratio method / reference on the pairs, (both + method_only) / (both +
  // reference_only), and its 95 % interval: log scale, matched-pairs delta method,
  // Var(ln R) = (method_only + reference_only) / ((both + method_only)(both + reference_only)),
  // with 0.5 added to both discordant counts in it when one of them is 0. NaN where undefined:
  // all three when the reference never collided, the interval when the method never did.
  double ratio = 0, ratio_low = 0, ratio_high = 0;
};

// Fills ratio, ratio_low, ratio_high of p from its counts.
void SetPairedRatio(PairedStat* p);

// Two-sided exact binomial test of b successes in b + c trials at p = 1/2.
double SignTestP(int b, int c);

// Every method at k (and no-filter rows) against each reference that has records at k or at
// kAllAgents (a reference method's row at k is preferred); a method is not compared with itself.
std::vector<PairedStat> PairedCollisions(const std::vector<EpisodeRecord>& records, int k,
                                         const std::vector<std::string>& references);

// One MethodStats per (method, k) among non-log records, sorted by method then k (kAllAgents
// last). Log records give the progress reference.
std::vector<MethodStats> Aggregate(const std::vector<EpisodeRecord>& records, const AggregateOptions& options = {});

}  // namespace rdar::eval
