#include "common/plot/plot.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <cairo/cairo.h>
#include <fmt/format.h>

namespace rdar::plot {

void SeriesColour(int i, double* r, double* g, double* b) {
  static const double kPalette[][3] = {{0.12, 0.47, 0.71}, {0.89, 0.10, 0.11}, {0.17, 0.63, 0.17}, {1.00, 0.50, 0.05},
                                       {0.58, 0.40, 0.74}, {0.55, 0.34, 0.29}, {0.89, 0.47, 0.76}, {0.50, 0.50, 0.50},
                                       {0.74, 0.74, 0.13}, {0.09, 0.75, 0.81}};
  const auto& c = kPalette[i % 10];
  *r = c[0];
  *g = c[1];
  *b = c[2];
}

namespace {

// "Nice" tick step for a range.
double NiceStep(double range, int target) {
  if (!(range > 0)) return 1;
  const double raw = range / target;
  const double mag = std::pow(10, std::floor(std::log10(raw)));
  const double n = raw / mag;
  return mag * (n < 1.5 ? 1 : n < 3 ? 2 : n < 7 ? 5 : 10);
}

std::string Tick(double v) {
  if (v == 0) return "0";
  const double a = std::fabs(v);
  if (a >= 1e5 || a < 1e-3) return fmt::format("{:.1e}", v);
  if (a >= 100) return fmt::format("{:.0f}", v);
  if (a >= 1) return fmt::format("{:.4g}", v);
  return fmt::format("{:.3g}", v);
}

void DrawPanel(cairo_t* cr, const Panel& p, double x0, double y0, double w, double h) {
  const double left = 70, right = 15, top = 30, bottom = 45;
  const double pw = w - left - right, ph = h - top - bottom;
  double xmin = std::numeric_limits<double>::infinity(), xmax = -xmin, ymin = xmin, ymax = -xmin;
  auto tx = [&p](double x) { return p.log_x ? std::log10(std::max(x, 1e-12)) : x; };
  for (const auto& s : p.series) {
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.y[i])) continue;
      xmin = std::min(xmin, tx(s.x[i]));
      xmax = std::max(xmax, tx(s.x[i]));
      ymin = std::min(ymin, s.y_low.empty() ? s.y[i] : s.y_low[i]);
      ymax = std::max(ymax, s.y_high.empty() ? s.y[i] : s.y_high[i]);
    }
  }
  if (!std::isfinite(xmin)) { xmin = 0; xmax = 1; ymin = 0; ymax = 1; }
  if (xmax - xmin < 1e-12) { xmin -= 0.5; xmax += 0.5; }
  if (ymax - ymin < 1e-12) { ymin -= 0.5; ymax += 0.5; }
  const double ypad = 0.05 * (ymax - ymin);
  ymin -= ypad;
  ymax += ypad;
  auto X = [&](double x) { return x0 + left + (tx(x) - xmin) / (xmax - xmin) * pw; };
  auto Y = [&](double y) { return y0 + top + ph - (y - ymin) / (ymax - ymin) * ph; };

  // Frame, grid and ticks.
  cairo_set_source_rgb(cr, 0, 0, 0);
  cairo_set_line_width(cr, 1);
  cairo_rectangle(cr, x0 + left, y0 + top, pw, ph);
  cairo_stroke(cr);
  cairo_select_font_face(cr, "sans-serif", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_NORMAL);
  cairo_set_font_size(cr, 11);
  cairo_text_extents_t ext;
  const double ys = NiceStep(ymax - ymin, 5);
  for (double v = std::ceil(ymin / ys) * ys; v <= ymax; v += ys) {
    cairo_set_source_rgb(cr, 0.88, 0.88, 0.88);
    cairo_move_to(cr, x0 + left, Y(v));
    cairo_line_to(cr, x0 + left + pw, Y(v));
    cairo_stroke(cr);
    cairo_set_source_rgb(cr, 0, 0, 0);
    std::string t = Tick(v);
    cairo_text_extents(cr, t.c_str(), &ext);
    cairo_move_to(cr, x0 + left - ext.width - 6, Y(v) + ext.height / 2);
    cairo_show_text(cr, t.c_str());
  }
  const double xs = NiceStep(xmax - xmin, 6);
  for (double v = std::ceil(xmin / xs) * xs; v <= xmax + 1e-9; v += xs) {
    const double px = x0 + left + (v - xmin) / (xmax - xmin) * pw;
    cairo_set_source_rgb(cr, 0.88, 0.88, 0.88);
    cairo_move_to(cr, px, y0 + top);
    cairo_line_to(cr, px, y0 + top + ph);
    cairo_stroke(cr);
    cairo_set_source_rgb(cr, 0, 0, 0);
    std::string t = Tick(p.log_x ? std::pow(10, v) : v);
    cairo_text_extents(cr, t.c_str(), &ext);
    cairo_move_to(cr, px - ext.width / 2, y0 + top + ph + 15);
    cairo_show_text(cr, t.c_str());
  }
  // Labels.
  cairo_set_font_size(cr, 13);
  cairo_text_extents(cr, p.title.c_str(), &ext);
  cairo_move_to(cr, x0 + left + (pw - ext.width) / 2, y0 + 20);
  cairo_show_text(cr, p.title.c_str());
  cairo_set_font_size(cr, 11);
  cairo_text_extents(cr, p.x_label.c_str(), &ext);
  cairo_move_to(cr, x0 + left + (pw - ext.width) / 2, y0 + h - 10);
  cairo_show_text(cr, p.x_label.c_str());
  cairo_save(cr);
  cairo_text_extents(cr, p.y_label.c_str(), &ext);
  cairo_move_to(cr, x0 + 14, y0 + top + (ph + ext.width) / 2);
  cairo_rotate(cr, -M_PI / 2);
  cairo_show_text(cr, p.y_label.c_str());
  cairo_restore(cr);

  // Series: band, line, markers; legend top-right.
  cairo_save(cr);
  cairo_rectangle(cr, x0 + left, y0 + top, pw, ph);
  cairo_clip(cr);
  for (size_t si = 0; si < p.series.size(); ++si) {
    const auto& s = p.series[si];
    double r, g, b;
    SeriesColour(static_cast<int>(si), &r, &g, &b);
    if (!s.y_low.empty() && s.x.size() > 1) {
      cairo_set_source_rgba(cr, r, g, b, 0.18);
      for (size_t i = 0; i < s.x.size(); ++i) (i ? cairo_line_to : cairo_move_to)(cr, X(s.x[i]), Y(s.y_high[i]));
      for (size_t i = s.x.size(); i-- > 0;) cairo_line_to(cr, X(s.x[i]), Y(s.y_low[i]));
      cairo_close_path(cr);
      cairo_fill(cr);
    }
    cairo_set_source_rgb(cr, r, g, b);
    cairo_set_line_width(cr, 2);
    bool pen = false;
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!std::isfinite(s.y[i])) { pen = false; continue; }
      (pen ? cairo_line_to : cairo_move_to)(cr, X(s.x[i]), Y(s.y[i]));
      pen = true;
    }
    cairo_stroke(cr);
    if (s.x.size() <= 40) {
      for (size_t i = 0; i < s.x.size(); ++i) {
        if (!std::isfinite(s.y[i])) continue;
        cairo_arc(cr, X(s.x[i]), Y(s.y[i]), 3, 0, 2 * M_PI);
        cairo_fill(cr);
      }
    }
  }
  cairo_restore(cr);
  double ly = y0 + top + 14;
  for (size_t si = 0; si < p.series.size(); ++si) {
    double r, g, b;
    SeriesColour(static_cast<int>(si), &r, &g, &b);
    cairo_text_extents(cr, p.series[si].name.c_str(), &ext);
    const double lx = x0 + left + pw - ext.width - 30;
    cairo_set_source_rgba(cr, 1, 1, 1, 0.8);
    cairo_rectangle(cr, lx - 4, ly - 10, ext.width + 32, 14);
    cairo_fill(cr);
    cairo_set_source_rgb(cr, r, g, b);
    cairo_rectangle(cr, lx, ly - 6, 16, 4);
    cairo_fill(cr);
    cairo_set_source_rgb(cr, 0, 0, 0);
    cairo_move_to(cr, lx + 22, ly);
    cairo_show_text(cr, p.series[si].name.c_str());
    ly += 15;
  }
}

}  // namespace

Status WritePng(const Figure& fig, const std::string& path) {
  if (fig.panels.empty()) return Status::InvalidArgument("figure '" + fig.title + "' has no panels");
  for (const auto& p : fig.panels) {
    for (const auto& s : p.series) {
      if (s.x.size() != s.y.size() || (!s.y_low.empty() && s.y_low.size() != s.y.size()) ||
          (!s.y_high.empty() && s.y_high.size() != s.y.size())) {
        return Status::InvalidArgument(fmt::format("series '{}' of panel '{}': x, y and band lengths differ", s.name, p.title));
      }
    }
  }
  const int cols = std::max(1, std::min<int>(fig.columns, static_cast<int>(fig.panels.size())));
  const int rows = (static_cast<int>(fig.panels.size()) + cols - 1) / cols;
  const int title_h = fig.title.empty() ? 0 : 34;
  const int W = cols * fig.panel_width, H = rows * fig.panel_height + title_h;
  cairo_surface_t* surf = cairo_image_surface_create(CAIRO_FORMAT_RGB24, W, H);
  cairo_t* cr = cairo_create(surf);
  cairo_set_source_rgb(cr, 1, 1, 1);
  cairo_paint(cr);
  if (!fig.title.empty()) {
    cairo_select_font_face(cr, "sans-serif", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_BOLD);
    cairo_set_font_size(cr, 16);
    cairo_text_extents_t ext;
    cairo_text_extents(cr, fig.title.c_str(), &ext);
    cairo_set_source_rgb(cr, 0, 0, 0);
    cairo_move_to(cr, (W - ext.width) / 2, 24);
    cairo_show_text(cr, fig.title.c_str());
  }
  for (size_t i = 0; i < fig.panels.size(); ++i) {
    DrawPanel(cr, fig.panels[i], (i % cols) * fig.panel_width, title_h + (i / cols) * fig.panel_height,
              fig.panel_width, fig.panel_height);
  }
  cairo_destroy(cr);
  const cairo_status_t st = cairo_surface_write_to_png(surf, path.c_str());
  cairo_surface_destroy(surf);
  if (st != CAIRO_STATUS_SUCCESS) {
    return Status::IoError(fmt::format("cannot write PNG '{}': {}", path, cairo_status_to_string(st)));
  }
  return Status::Ok();
}

}  // namespace rdar::plot
