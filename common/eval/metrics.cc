#include "common/eval/metrics.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>

namespace rdar::eval {

Interval Wilson(int successes, int n, double z) {
  if (n <= 0) return {0, 0, 1};
  const double p = static_cast<double>(successes) / n, z2 = z * z;
  const double denom = 1 + z2 / n;
  const double centre = (p + z2 / (2 * n)) / denom;
  const double half = z * std::sqrt(p * (1 - p) / n + z2 / (4.0 * n * n)) / denom;
  return {p, std::max(0.0, centre - half), std::min(1.0, centre + half)};
}

double StudentT975(int dof) {
  static const double table[] = {0,      12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228,
                                 2.201, 2.179,  2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086,
                                 2.080, 2.074,  2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042};
  if (dof <= 0) return std::numeric_limits<double>::quiet_NaN();
  if (dof <= 30) return table[dof];
  const double z = 1.959964, n = dof;
  return z + (z * z * z + z) / (4 * n) + (5 * std::pow(z, 5) + 16 * z * z * z + 3 * z) / (96 * n * n);
}

Interval MeanInterval(const std::vector<double>& v) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  if (v.empty()) return {nan, nan, nan};
  double m = 0;
  for (double x : v) m += x;
  m /= v.size();
  if (v.size() == 1) return {m, m, m};
  double ss = 0;
  for (double x : v) ss += (x - m) * (x - m);
  const double sd = std::sqrt(ss / (v.size() - 1));
  const double h = StudentT975(static_cast<int>(v.size()) - 1) * sd / std::sqrt(static_cast<double>(v.size()));
  return {m, m - h, m + h};
}

std::vector<MethodStats> Aggregate(const std::vector<EpisodeRecord>& records, const AggregateOptions& options) {
  std::map<std::pair<std::string, uint64_t>, double> log_progress;
  for (const EpisodeRecord& r : records)
    // The log's progress is the reference only when it ran its course: a log that its own
    // collision or off-road ended after a few metres says nothing about the rest of the episode.
    if (r.method == kLogMethod && !r.failed() && sim::RanItsCourse(r.done_reason))
      log_progress[{r.scenario, r.seed}] = r.progress_m;
  // k order: kAllAgents after every finite k.
  auto korder = [](int k) { return k == kAllAgents ? std::numeric_limits<int>::max() : k; };
  std::map<std::pair<std::string, int>, std::vector<const EpisodeRecord*>> groups;
  for (const EpisodeRecord& r : records)
    if (r.method != kLogMethod || options.log_row) groups[{r.method, korder(r.k)}].push_back(&r);
  std::vector<MethodStats> out;
  for (const auto& [key, recs] : groups) {
    MethodStats m;
    m.method = key.first;
    m.k = recs.front()->k;
    std::vector<double> comfort, ratio;
    double present = 0, score = 0;
    for (const EpisodeRecord* r : recs) {
      if (r->failed()) {
        ++m.failed;
        continue;
      }
      ++m.episodes;
      m.collision.count += r->collision;
      m.off_road.count += r->off_road;
      m.red_light.count += r->red_light;
      m.stop_line.count += r->stop_line;
      comfort.push_back(r->comfort_mean);
      present += r->mean_present;
      score += r->score_s_per_step;
      auto it = log_progress.find({r->scenario, r->seed});
      if (it != log_progress.end() && it->second >= options.min_log_progress_m) ratio.push_back(r->progress_m / it->second);
      else ++m.progress_missing;
    }
    for (RateStat* s : {&m.collision, &m.off_road, &m.red_light, &m.stop_line}) s->rate = Wilson(s->count, m.episodes);
    m.comfort = MeanInterval(comfort);
    // Comfort lies in [0, 1]: a t interval from few episodes is clipped to the metric's range.
    m.comfort.low = std::max(0.0, m.comfort.low);
    m.comfort.high = std::min(1.0, m.comfort.high);
    m.progress_ratio = MeanInterval(ratio);
    m.progress_ratio.low = std::max(0.0, m.progress_ratio.low);  // a ratio of distances is never negative
    m.progress_n = static_cast<int>(ratio.size());
    if (m.episodes > 0) {
      m.mean_present = present / m.episodes;
      m.score_ms_per_step = 1e3 * score / m.episodes;
    }
    out.push_back(std::move(m));
  }
  return out;
}

double SignTestP(int b, int c) {
  const int n = b + c, m = std::min(b, c);
  if (n == 0) return 1.0;
  // P(X ≤ m) for X ~ Bin(n, 1/2), summed in log space (n may be thousands).
  double tail = 0, log_c = 0;  // log C(n, 0)
  const double log_half_n = n * std::log(0.5);
  for (int i = 0; i <= m; ++i) {
    if (i > 0) log_c += std::log(static_cast<double>(n - i + 1)) - std::log(static_cast<double>(i));
    tail += std::exp(log_c + log_half_n);
  }
  return std::min(1.0, 2.0 * tail);
}

void SetPairedRatio(PairedStat* p) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double m = p->both + p->method_only, r = p->both + p->reference_only;
  p->ratio = p->ratio_low = p->ratio_high = nan;
  if (r <= 0) return;
  p->ratio = m / r;
  if (m <= 0) return;
  // With no discordant pair on one side the plain variance understates the spread (none at all
  // when both sides are 0): add 0.5 to both discordant counts in it, as for an empty cell.
  const double half = p->method_only == 0 || p->reference_only == 0 ? 0.5 : 0.0;
  const double b = p->method_only + half, c = p->reference_only + half;
  const double z = 1.959963984540054;  // the normal distribution's 97.5 % quantile
  const double se = std::sqrt((b + c) / ((p->both + b) * (p->both + c)));
  p->ratio_low = p->ratio * std::exp(-z * se);
  p->ratio_high = p->ratio * std::exp(z * se);
}

std::vector<PairedStat> PairedCollisions(const std::vector<EpisodeRecord>& records, int k,
                                         const std::vector<std::string>& references) {
  // (method, k) → (scenario, seed) → collided, valid episodes only.
  std::map<std::pair<std::string, int>, std::map<std::pair<std::string, uint64_t>, bool>> by;
  for (const EpisodeRecord& r : records) {
    if (r.method == kLogMethod || r.failed()) continue;
    by[{r.method, r.k}][{r.scenario, r.seed}] = r.collision;
  }
  std::vector<PairedStat> out;
  for (const auto& [mk, eps] : by) {
    if (mk.second != k && mk.second != kAllAgents) continue;
    for (const std::string& ref : references) {
      if (ref == mk.first) continue;
      auto it = by.find({ref, k});
      if (it == by.end()) it = by.find({ref, kAllAgents});
      if (it == by.end()) continue;
      PairedStat p;
      p.method = mk.first;
      p.k = mk.second;
      p.reference = ref;
      for (const auto& [pair, collided] : eps) {
        auto q = it->second.find(pair);
        if (q == it->second.end()) continue;
        ++p.pairs;
        p.both += collided && q->second;
        p.method_only += collided && !q->second;
        p.reference_only += !collided && q->second;
      }
      p.p_value = SignTestP(p.method_only, p.reference_only);
      SetPairedRatio(&p);
      out.push_back(p);
    }
  }
  return out;
}

}  // namespace rdar::eval
