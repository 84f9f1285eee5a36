#include "common/eval/report.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <functional>
#include <map>
#include <random>
#include <set>

#include <fmt/format.h>

#include "common/eval/method_registry.h"
#include "common/plot/plot.h"
#include "common/testing/scenes.h"

namespace rdar::eval {
namespace {

std::string Pct(const RateStat& r) {
  return fmt::format("{:.2f} [{:.2f}, {:.2f}] ({})", 100 * r.rate.value, 100 * r.rate.low, 100 * r.rate.high, r.count);
}
// "1.33 [0.62, 2.85]"; "-" where the ratio is undefined, "0.00 [-]" where only its interval is.
std::string RatioCell(const PairedStat& p) {
  if (!std::isfinite(p.ratio)) return "-";
  if (!std::isfinite(p.ratio_low)) return fmt::format("{:.2f} [-]", p.ratio);
  return fmt::format("{:.2f} [{:.2f}, {:.2f}]", p.ratio, p.ratio_low, p.ratio_high);
}

std::string Iv(const Interval& i, int prec = 3) {
  if (std::isnan(i.value)) return "n/a";
  return fmt::format("{:.{}f} [{:.{}f}, {:.{}f}]", i.value, prec, i.low, prec, i.high, prec);
}
std::string KName(int k) { return k == kAllAgents ? "all" : std::to_string(k); }

std::vector<const MethodStats*> TableRows(const ReportInputs& in) {
  std::vector<const MethodStats*> rows;
  for (const MethodStats& m : in.stats)
    if (m.k == in.table_k) rows.push_back(&m);
  for (const MethodStats& m : in.stats)
    if (m.k == kAllAgents) rows.push_back(&m);
  return rows;
}

// The registry's complexity class of a table row's method ("" when its kind is unknown).
std::string ComplexityClass(const ReportInputs& in, const std::string& method) {
  const auto it = in.method_kinds.find(method);
  const MethodInfo* info = FindMethod(it != in.method_kinds.end() ? it->second : method);
  return info ? info->complexity : "";
}

// Class and measured scoring cost of a method.
std::string ComplexityCell(const ReportInputs& in, const MethodStats& m) {
  const std::string cls = ComplexityClass(in, m.method);
  std::string measured = m.score_ms_per_step > 0 ? fmt::format("{:.3f} ms/step", m.score_ms_per_step) : "";
  if (cls.empty()) return measured.empty() ? "-" : measured;
  return measured.empty() ? cls : fmt::format("{}, {}", cls, measured);
}

Status OpenOut(const std::string& path, std::ofstream* f) {
  f->open(path, std::ios::trunc);
  if (!*f) return Status::IoError(fmt::format("{}: cannot write", path));
  return Status::Ok();
}

}  // namespace

Result<std::vector<ComplexityPoint>> MeasureComplexity(const std::vector<TimedMethod>& methods, const scene::SceneSpec& spec,
                                                       const std::vector<int>& ns, int reps, uint64_t seed) {
  for (const TimedMethod& m : methods)
    if (!FindMethod(m.kind)) return Status::InvalidArgument(fmt::format("complexity: method '{}' of unknown kind '{}'", m.label, m.kind));
  std::vector<ComplexityPoint> out;
  std::mt19937_64 rng(seed);
  for (int n : ns) {
    if (n < 0 || n > spec.max_agents)
      return Status::OutOfRange(fmt::format("complexity N = {}: expected 0..{}", n, spec.max_agents));
    const scene::Scene sc = testing::RandomScene(spec, n, rng);
    for (const TimedMethod& m : methods) {
      RelevanceScorer* s = m.scorer;
      std::vector<SlotScores> tmp;
      RDAR_RETURN_IF_ERROR(s->Score({&sc}, &tmp));  // warm-up
      std::vector<double> t;
      for (int r = 0; r < std::max(1, reps); ++r) {
        const auto t0 = std::chrono::steady_clock::now();
        RDAR_RETURN_IF_ERROR(s->Score({&sc}, &tmp));
        t.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      }
      std::nth_element(t.begin(), t.begin() + t.size() / 2, t.end());
      out.push_back({m.label, n, t[t.size() / 2], s->FlopsPerScene(n), FindMethod(m.kind)->complexity});
    }
  }
  return out;
}

Status WriteTable1Markdown(const ReportInputs& in, const std::string& path) {
  std::ofstream f;
  RDAR_RETURN_IF_ERROR(OpenOut(path, &f));
  f << "# " << in.title << " — Table 1 (k = " << in.table_k << ")\n\n";
  f << "Rates in % with 95 % Wilson intervals and (count); comfort and relative progress: mean with 95 % t interval.\n\n";
  f << "| Method | k | Episodes | Collisions [%] | Off-road [%] | Traffic light [%] | Stop line [%] | Comfort | Rel. progress | Complexity |\n";
  f << "|---|---|---|---|---|---|---|---|---|---|\n";
  for (const MethodStats* m : TableRows(in)) {
    f << fmt::format("| {} | {} | {}{} | {} | {} | {} | {} | {} | {} (n={}) | {} |\n", m->method, KName(m->k), m->episodes,
                     m->failed ? fmt::format(" (+{} failed)", m->failed) : "", Pct(m->collision), Pct(m->off_road),
                     Pct(m->red_light), Pct(m->stop_line), Iv(m->comfort), Iv(m->progress_ratio), m->progress_n,
                     ComplexityCell(in, *m));
  }
  if (!in.paired.empty()) {
    f << "\nPaired collisions on the same pairs (scenario, seed) against each reference: pairs both ran, "
         "pairs where only the method collided / only the reference did, exact two-sided sign test; the ratio of the "
         "two collision rates on those pairs with its 95 % interval (matched-pairs delta method on the log scale; "
         "'-' where the reference never collided).\n\n";
    f << "| Method | k | Reference | Pairs | Method only | Reference only | p (sign test) | Collision ratio |\n"
         "|---|---|---|---|---|---|---|---|\n";
    for (const PairedStat& p : in.paired)
      f << fmt::format("| {} | {} | {} | {} | {} | {} | {:.3g} | {} |\n", p.method, KName(p.k), p.reference, p.pairs, p.method_only,
                       p.reference_only, p.p_value, RatioCell(p));
  }
  if (!f) return Status::IoError(fmt::format("{}: write failed", path));
  return Status::Ok();
}

Status WriteTable1ByScenario(const std::vector<EpisodeRecord>& records, int table_k, const std::string& path) {
  std::vector<std::string> order;
  std::map<std::string, std::vector<EpisodeRecord>> of;
  for (const EpisodeRecord& r : records) {
    auto [it, fresh] = of.try_emplace(r.scenario);
    if (fresh) order.push_back(r.scenario);
    it->second.push_back(r);
  }
  std::ofstream f;
  RDAR_RETURN_IF_ERROR(OpenOut(path, &f));
  f << "# Table 1 per scenario (k = " << table_k << ")\n\n"
    << "Counts of episodes with each event; collisions also in % with the 95 % Wilson interval. `log`: SUMO's own "
       "driver drives the ego (the reference; its progress is the denominator of the relative progress).\n";
  for (const std::string& sc : order) {
    const std::vector<EpisodeRecord>& recs = of[sc];
    f << "\n## " << sc << "\n\n| Method | k | Episodes | Collisions [%] | Off-road | Traffic light | Stop line | Rel. progress |\n"
      << "|---|---|---|---|---|---|---|---|\n";
    ReportInputs in;
    AggregateOptions with_log;
    with_log.log_row = true;
    in.stats = Aggregate(recs, with_log);
    in.table_k = table_k;
    for (const MethodStats& m : in.stats)
      if (m.method == kLogMethod)
        f << fmt::format("| {} | all | {}{} | {} | {} | {} | {} | 1 |\n", kLogMethod, m.episodes,
                         m.failed ? fmt::format(" (+{} failed)", m.failed) : "", Pct(m.collision), m.off_road.count, m.red_light.count,
                         m.stop_line.count);
    for (const MethodStats* m : TableRows(in)) {
      if (m->method == kLogMethod) continue;  // its own row above
      f << fmt::format("| {} | {} | {}{} | {} | {} | {} | {} | {} (n={}) |\n", m->method, KName(m->k), m->episodes,
                       m->failed ? fmt::format(" (+{} failed)", m->failed) : "", Pct(m->collision), m->off_road.count,
                       m->red_light.count, m->stop_line.count, Iv(m->progress_ratio), m->progress_n);
    }
  }
  if (!f) return Status::IoError(fmt::format("{}: write failed", path));
  return Status::Ok();
}

Status WritePairedCsv(const ReportInputs& in, const std::string& path) {
  std::ofstream f;
  RDAR_RETURN_IF_ERROR(OpenOut(path, &f));
  f << "method,k,reference,pairs,both,method_only,reference_only,p_value,ratio,ratio_low,ratio_high\n";
  auto num = [](double v) { return std::isfinite(v) ? fmt::format("{:.6g}", v) : std::string(); };
  for (const PairedStat& p : in.paired)
    f << fmt::format("{},{},{},{},{},{},{},{:.6g},{},{},{}\n", p.method, KName(p.k), p.reference, p.pairs, p.both, p.method_only,
                     p.reference_only, p.p_value, num(p.ratio), num(p.ratio_low), num(p.ratio_high));
  if (!f) return Status::IoError(fmt::format("{}: write failed", path));
  return Status::Ok();
}

Status WriteTable1Csv(const ReportInputs& in, const std::string& path) {
  std::ofstream f;
  RDAR_RETURN_IF_ERROR(OpenOut(path, &f));
  f << "method,k,episodes,failed";
  for (const char* r : {"collision", "off_road", "traffic_light", "stop_line"})
    f << fmt::format(",{0}_pct,{0}_lo,{0}_hi,{0}_count", r);
  f << ",comfort,comfort_lo,comfort_hi,progress_ratio,progress_ratio_lo,progress_ratio_hi,progress_n,mean_agents,score_ms_per_step,complexity\n";
  for (const MethodStats* m : TableRows(in)) {
    f << fmt::format("{},{},{},{}", m->method, KName(m->k), m->episodes, m->failed);
    for (const RateStat* r : {&m->collision, &m->off_road, &m->red_light, &m->stop_line})
      f << fmt::format(",{:.4f},{:.4f},{:.4f},{}", 100 * r->rate.value, 100 * r->rate.low, 100 * r->rate.high, r->count);
    f << fmt::format(",{:.5f},{:.5f},{:.5f},{:.5f},{:.5f},{:.5f},{},{:.2f},{:.5f},", m->comfort.value, m->comfort.low, m->comfort.high,
                     m->progress_ratio.value, m->progress_ratio.low, m->progress_ratio.high, m->progress_n, m->mean_present,
                     m->score_ms_per_step);
    f << ComplexityClass(in, m->method) << "\n";
  }
  if (!f) return Status::IoError(fmt::format("{}: write failed", path));
  return Status::Ok();
}

static const std::vector<MethodStats>& CurveStats(const ReportInputs& in) { return in.curve_stats.empty() ? in.stats : in.curve_stats; }

Status WriteAllStatsCsv(const ReportInputs& in, const std::string& path) {
  std::ofstream f;
  RDAR_RETURN_IF_ERROR(OpenOut(path, &f));
  f << "method,k,episodes,failed,collision_pct,collision_lo,collision_hi,off_road_pct,traffic_light_pct,stop_line_pct,comfort,progress_ratio,progress_n\n";
  for (const MethodStats& m : CurveStats(in))
    f << fmt::format("{},{},{},{},{:.4f},{:.4f},{:.4f},{:.4f},{:.4f},{:.4f},{:.5f},{:.5f},{}\n", m.method, KName(m.k), m.episodes, m.failed,
                     100 * m.collision.rate.value, 100 * m.collision.rate.low, 100 * m.collision.rate.high,
                     100 * m.off_road.rate.value, 100 * m.red_light.rate.value, 100 * m.stop_line.rate.value, m.comfort.value,
                     m.progress_ratio.value, m.progress_n);
  if (!f) return Status::IoError(fmt::format("{}: write failed", path));
  return Status::Ok();
}

Status WriteMetricsVsK(const ReportInputs& in, const std::string& path) {
  struct Metric {
    const char* title;
    const char* ylabel;
    std::function<Interval(const MethodStats&)> get;
  };
  auto pct = [](const RateStat& r) { return Interval{100 * r.rate.value, 100 * r.rate.low, 100 * r.rate.high}; };
  const std::vector<Metric> metrics = {
      {"Collisions", "%", [&](const MethodStats& m) { return pct(m.collision); }},
      {"Off-road", "%", [&](const MethodStats& m) { return pct(m.off_road); }},
      {"Traffic light", "%", [&](const MethodStats& m) { return pct(m.red_light); }},
      {"Stop line", "%", [&](const MethodStats& m) { return pct(m.stop_line); }},
      {"Comfort", "0-1", [](const MethodStats& m) { return m.comfort; }},
      {"Relative progress", "ratio to log", [](const MethodStats& m) { return m.progress_ratio; }},
  };
  int kmin = 1 << 30, kmax = -1;
  std::vector<std::string> methods;
  for (const MethodStats& m : CurveStats(in)) {
    if (m.k != kAllAgents) {
      kmin = std::min(kmin, m.k);
      kmax = std::max(kmax, m.k);
    }
    if (std::find(methods.begin(), methods.end(), m.method) == methods.end()) methods.push_back(m.method);
  }
  if (kmax < 0) return Status::InvalidArgument("metrics vs k: no finite-k results");
  plot::Figure fig;
  fig.title = in.title + ": metrics against k";
  fig.columns = 3;
  fig.panel_width = 460;
  fig.panel_height = 320;
  for (const Metric& mt : metrics) {
    plot::Panel p;
    p.title = mt.title;
    p.x_label = "k (agents shown)";
    p.y_label = mt.ylabel;
    for (const std::string& name : methods) {
      plot::Series s;
      s.name = name;
      std::vector<const MethodStats*> rows;
      const MethodStats* all = nullptr;
      for (const MethodStats& m : CurveStats(in))
        if (m.method == name) {
          if (m.k == kAllAgents) all = &m;
          else rows.push_back(&m);
        }
      std::sort(rows.begin(), rows.end(), [](auto* a, auto* b) { return a->k < b->k; });
      auto push = [&](double x, const Interval& v) {
        if (std::isnan(v.value)) return;
        s.x.push_back(x);
        s.y.push_back(v.value);
        s.y_low.push_back(v.low);
        s.y_high.push_back(v.high);
      };
      if (rows.empty() && all) {  // no filter: a flat line over the k range
        push(kmin, mt.get(*all));
        push(kmax, mt.get(*all));
      } else {
        for (const MethodStats* m : rows) push(m->k, mt.get(*m));
      }
      if (!s.x.empty()) p.series.push_back(std::move(s));
    }
    if (!p.series.empty()) fig.panels.push_back(std::move(p));
  }
  return plot::WritePng(fig, path);
}

Status WriteComplexityCsv(const std::vector<ComplexityPoint>& points, const std::string& path) {
  std::ofstream f;
  RDAR_RETURN_IF_ERROR(OpenOut(path, &f));
  f << "method,n,ms_per_step,flops,complexity\n";
  for (const ComplexityPoint& c : points)
    f << fmt::format("{},{},{:.6f},{:.6g},{}\n", c.method, c.n, 1e3 * c.seconds, c.flops, c.complexity_class);
  if (!f) return Status::IoError(fmt::format("{}: write failed", path));
  return Status::Ok();
}

Status WriteComplexityPlot(const std::vector<ComplexityPoint>& points, const std::string& path) {
  plot::Figure fig;
  fig.title = "Scoring cost against the number N of agents";
  fig.columns = 2;
  plot::Panel time_p{"Measured scoring time per step", "N (agents present)", "ms / step (log10)", {}, false};
  plot::Panel flop_p{"FLOPs per step", "N (agents present)", "FLOPs (log10)", {}, false};
  std::vector<std::string> methods;
  for (const ComplexityPoint& c : points)
    if (std::find(methods.begin(), methods.end(), c.method) == methods.end()) methods.push_back(c.method);
  for (const std::string& m : methods) {
    plot::Series t{m, {}, {}, {}, {}}, fl{m, {}, {}, {}, {}};
    for (const ComplexityPoint& c : points) {
      if (c.method != m) continue;
      if (c.seconds > 0) {
        t.x.push_back(c.n);
        t.y.push_back(std::log10(1e3 * c.seconds));
      }
      if (c.flops > 0) {
        fl.x.push_back(c.n);
        fl.y.push_back(std::log10(c.flops));
      }
    }
    if (!t.x.empty()) time_p.series.push_back(t);
    if (!fl.x.empty()) flop_p.series.push_back(fl);
  }
  if (!time_p.series.empty()) fig.panels.push_back(time_p);
  if (!flop_p.series.empty()) fig.panels.push_back(flop_p);
  if (fig.panels.empty()) return Status::InvalidArgument("complexity plot: no points");
  return plot::WritePng(fig, path);
}

}  // namespace rdar::eval
