// rdar_plot_csv: draws columns of a CSV file (header row, numeric cells) as line plots to a PNG
// with common/plot (cairo): one panel per --y column, one series per value of --group (e.g. per
// process). Used by `deploy/rdar soak` for its resource figure. Thin main; single-threaded.
#include <cstdio>
#include <fstream>
#include <algorithm>
#include <map>
#include <sstream>

#include <CLI/CLI.hpp>

#include "common/plot/plot.h"

namespace {
std::vector<std::string> SplitCsv(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string cell;
  while (std::getline(ss, cell, ',')) out.push_back(cell);
  if (!line.empty() && line.back() == ',') out.emplace_back();
  return out;
}
}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Plot CSV columns to a PNG (one panel per --y column, one series per --group value)", "rdar_plot_csv"};
  std::string csv, out, x, group, title;
  std::vector<std::string> ys;
  int columns = 2;
  app.add_option("--csv", csv, "input CSV with a header row")->required()->check(CLI::ExistingFile);
  app.add_option("--out", out, "output PNG")->required();
  app.add_option("--x", x, "column of the x axis")->required();
  app.add_option("--y", ys, "columns to plot, one panel each (comma-separated)")->required()->delimiter(',');
  app.add_option("--group", group, "column whose values name the series (default: one series)");
  app.add_option("--title", title, "figure title");
  app.add_option("--columns", columns, "panels per row")->check(CLI::Range(1, 8));
  CLI11_PARSE(app, argc, argv);

  std::ifstream f(csv);
  std::string line;
  if (!std::getline(f, line)) {
    std::fprintf(stderr, "rdar_plot_csv: '%s' is empty\n", csv.c_str());
    return 1;
  }
  const auto header = SplitCsv(line);
  auto col = [&](const std::string& name) -> int {
    for (size_t i = 0; i < header.size(); ++i) if (header[i] == name) return static_cast<int>(i);
    return -1;
  };
  const int xi = col(x), gi = group.empty() ? -1 : col(group);
  if (xi < 0 || (!group.empty() && gi < 0)) {
    std::fprintf(stderr, "rdar_plot_csv: no column '%s' in %s\n", xi < 0 ? x.c_str() : group.c_str(), csv.c_str());
    return 2;
  }
  std::vector<int> yi;
  for (const auto& y : ys) {
    yi.push_back(col(y));
    if (yi.back() < 0) {
      std::fprintf(stderr, "rdar_plot_csv: no column '%s' in %s\n", y.c_str(), csv.c_str());
      return 2;
    }
  }
  // series[panel][group] in the order groups first appear.
  std::vector<std::map<std::string, rdar::plot::Series>> series(ys.size());
  std::vector<std::string> order;
  int row = 1;
  while (std::getline(f, line)) {
    ++row;
    if (line.empty()) continue;
    const auto cells = SplitCsv(line);
    const std::string g = gi >= 0 && gi < static_cast<int>(cells.size()) ? cells[gi] : "";
    if (std::find(order.begin(), order.end(), g) == order.end()) order.push_back(g);
    try {
      const double xv = std::stod(cells.at(xi));
      for (size_t p = 0; p < ys.size(); ++p) {
        const std::string& c = cells.at(yi[p]);
        if (c.empty()) continue;  // no value in this row
        auto& s = series[p][g];
        s.name = g.empty() ? ys[p] : g;
        s.x.push_back(xv);
        s.y.push_back(std::stod(c));
      }
    } catch (const std::exception&) {
      std::fprintf(stderr, "rdar_plot_csv: %s:%d: not a numeric row\n", csv.c_str(), row);
      return 1;
    }
  }
  rdar::plot::Figure fig;
  fig.title = title;
  fig.columns = columns;
  for (size_t p = 0; p < ys.size(); ++p) {
    rdar::plot::Panel panel;
    panel.title = ys[p];
    panel.x_label = x;
    panel.y_label = ys[p];
    for (const auto& g : order) {
      auto it = series[p].find(g);
      if (it != series[p].end()) panel.series.push_back(it->second);
    }
    fig.panels.push_back(std::move(panel));
  }
  auto st = rdar::plot::WritePng(fig, out);
  if (!st.ok()) {
    std::fprintf(stderr, "rdar_plot_csv: %s\n", st.ToString().c_str());
    return 1;
  }
  return 0;
}
