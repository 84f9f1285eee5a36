#include "common/eval/scene_picture.h"

#include <algorithm>
#include <cmath>

#include <cairo.h>
#include <fmt/format.h>

namespace rdar::eval {
namespace {

void TypeColour(int type, double* r, double* g, double* b) {
  switch (type) {
    case scene::kTypeTruckBus: *r = 0.45; *g = 0.35; *b = 0.60; break;
    case scene::kTypeBicycle: *r = 0.20; *g = 0.60; *b = 0.25; break;
    case scene::kTypePedestrian: *r = 0.85; *g = 0.55; *b = 0.15; break;
    default: *r = 0.35; *g = 0.55; *b = 0.80; break;
  }
}

void Box(cairo_t* cr, double x, double y, double c, double s, double len, double wid) {
  const double hl = len / 2, hw = wid / 2;
  const double px[4] = {hl, hl, -hl, -hl}, py[4] = {hw, -hw, -hw, hw};
  for (int i = 0; i < 4; ++i) {
    const double wx = x + c * px[i] - s * py[i], wy = y + s * px[i] + c * py[i];
    if (i == 0) cairo_move_to(cr, wx, wy);
    else cairo_line_to(cr, wx, wy);
  }
  cairo_close_path(cr);
}

}  // namespace

void RelevanceColour(double t, double* r, double* g, double* b) {
  t = std::clamp(t, 0.0, 1.0);
  // light blue (0.55, 0.80, 0.95) at 0 → yellow-orange (1.0, 0.75, 0.2) at 0.5 → red (0.85, 0.05, 0.05) at 1.
  if (t < 0.5) {
    const double u = t / 0.5;
    *r = 0.55 + u * (1.0 - 0.55);
    *g = 0.80 + u * (0.75 - 0.80);
    *b = 0.95 + u * (0.20 - 0.95);
  } else {
    const double u = (t - 0.5) / 0.5;
    *r = 1.0 + u * (0.85 - 1.0);
    *g = 0.75 + u * (0.05 - 0.75);
    *b = 0.20 + u * (0.05 - 0.20);
  }
}

Status WriteScenePng(const scene::SceneSpec& spec, const scene::Scene& sc, const SlotScores& scores, const std::vector<int>& visible,
                     const PictureOptions& o, const std::string& path) {
  if (o.width_px < 64 || o.height_px < 64 || o.view_m <= 0) return Status::InvalidArgument("picture: size must be ≥ 64 px and view_m > 0");
  cairo_surface_t* surf = cairo_image_surface_create(CAIRO_FORMAT_RGB24, o.width_px, o.height_px);
  cairo_t* cr = cairo_create(surf);
  cairo_set_source_rgb(cr, 0.97, 0.97, 0.95);
  cairo_paint(cr);
  // World (ego frame, x forward) → picture: the ego drives upwards.
  const double scale = std::min(o.width_px, o.height_px) / (2 * o.view_m);
  cairo_save(cr);
  cairo_translate(cr, o.width_px / 2.0, o.height_px / 2.0);
  cairo_scale(cr, scale, scale);
  cairo_rotate(cr, -M_PI / 2);  // +x (forward) → up; +y (left) → left
  cairo_scale(cr, 1, -1);
  cairo_translate(cr, -o.forward_m, 0);
  cairo_set_line_cap(cr, CAIRO_LINE_CAP_ROUND);
  cairo_set_line_join(cr, CAIRO_LINE_JOIN_ROUND);
  // Lanes: first the surfaces (width), then thin centrelines.
  const int rd = spec.road_dim();
  for (int pass = 0; pass < 2; ++pass) {
    for (int l = 0; l < spec.max_road; ++l) {
      if (!sc.road_mask[l]) continue;
      const float* f = sc.road.data() + static_cast<size_t>(l) * rd;
      int kind = 0;
      for (int k = 1; k < scene::kNumLaneKinds; ++k)
        if (f[spec.road_kind_index() + k] > f[spec.road_kind_index() + kind]) kind = k;
      for (int p = 0; p < spec.road_points; ++p) {
        if (p == 0) cairo_move_to(cr, f[0], f[1]);
        else cairo_line_to(cr, f[2 * p], f[2 * p + 1]);
      }
      if (pass == 0) {
        if (kind == scene::kLaneCar) cairo_set_source_rgb(cr, 0.78, 0.78, 0.78);
        else if (kind == scene::kLaneBike) cairo_set_source_rgb(cr, 0.75, 0.87, 0.75);
        else cairo_set_source_rgb(cr, 0.90, 0.88, 0.82);
        cairo_set_line_width(cr, std::max(0.5f, f[spec.road_width_index()]));
      } else {
        cairo_set_source_rgb(cr, 1, 1, 1);
        cairo_set_line_width(cr, 0.15);
      }
      cairo_stroke(cr);
      // Red/yellow signal at the lane end.
      if (pass == 1 && (f[spec.road_control_index() + scene::kCtrlRed] > 0.5 || f[spec.road_control_index() + scene::kCtrlYellow] > 0.5)) {
        const bool red = f[spec.road_control_index() + scene::kCtrlRed] > 0.5;
        cairo_set_source_rgb(cr, red ? 0.9 : 0.95, red ? 0.1 : 0.75, 0.1);
        const int e = spec.road_points - 1;
        cairo_arc(cr, f[2 * e], f[2 * e + 1], 0.8, 0, 2 * M_PI);
        cairo_fill(cr);
      }
    }
  }
  // Route.
  cairo_set_source_rgba(cr, 0.1, 0.3, 0.9, 0.5);
  cairo_set_line_width(cr, 0.5);
  bool any = false;
  for (int k = 0; k < spec.route_points; ++k) {
    if (!sc.route_mask[k]) break;
    if (!any) cairo_move_to(cr, sc.route[2 * k], sc.route[2 * k + 1]);
    else cairo_line_to(cr, sc.route[2 * k], sc.route[2 * k + 1]);
    any = true;
  }
  if (any) cairo_stroke(cr);
  // Agents.
  const int ad = spec.agent_dim();
  for (int i = 0; i < spec.max_agents; ++i) {
    if (!sc.agent_mask[i]) continue;
    const float* a = sc.agent(i, ad);
    double r, g, b;
    TypeColour(scene::AgentTypeOf(a), &r, &g, &b);
    Box(cr, a[scene::kAgX], a[scene::kAgY], a[scene::kAgCosH], a[scene::kAgSinH], std::max(0.5f, a[scene::kAgLength]),
        std::max(0.5f, a[scene::kAgWidth]));
    cairo_set_source_rgb(cr, r, g, b);
    cairo_fill_preserve(cr);
    cairo_set_source_rgb(cr, 0.15, 0.15, 0.15);
    cairo_set_line_width(cr, 0.12);
    cairo_stroke(cr);
  }
  // Ego in black.
  Box(cr, 0, 0, 1, 0, sc.ego[scene::kEgoLength] > 0 ? sc.ego[scene::kEgoLength] : 4.5,
      sc.ego[scene::kEgoWidth] > 0 ? sc.ego[scene::kEgoWidth] : 1.8);
  cairo_set_source_rgb(cr, 0, 0, 0);
  cairo_fill(cr);
  // Relevance dots over the visible agents, by rank of score (highest = red).
  std::vector<int> shown;
  for (int s : visible)
    if (s >= 0 && s < spec.max_agents && sc.agent_mask[s]) shown.push_back(s);
  if (!scores.empty())
    std::stable_sort(shown.begin(), shown.end(), [&](int x, int y) {
      const double a = std::isnan(scores[x]) ? -1e300 : scores[x], b = std::isnan(scores[y]) ? -1e300 : scores[y];
      return a > b;
    });
  // Colour by the score normalised over the shown agents (equal scores → equal colour, mid-scale).
  double lo = 1e300, hi = -1e300;
  for (int sl : shown)
    if (!scores.empty() && !std::isnan(scores[sl])) {
      lo = std::min(lo, scores[sl]);
      hi = std::max(hi, scores[sl]);
    }
  for (size_t j = 0; j < shown.size(); ++j) {
    const float* a = sc.agent(shown[j], ad);
    const double v = scores.empty() ? NoScore() : scores[shown[j]];
    const double t = (std::isnan(v) || !(hi > lo)) ? 0.5 : (v - lo) / (hi - lo);
    double r, g, b;
    RelevanceColour(t, &r, &g, &b);
    cairo_arc(cr, a[scene::kAgX], a[scene::kAgY], 1.3, 0, 2 * M_PI);
    cairo_set_source_rgb(cr, r, g, b);
    cairo_fill_preserve(cr);
    cairo_set_source_rgb(cr, 0, 0, 0);
    cairo_set_line_width(cr, 0.2);
    cairo_stroke(cr);
  }
  cairo_restore(cr);
  // Legend: colour scale bottom left, type swatches, title.
  const double lx = 16, ly = o.height_px - 40, lw = 160, lh = 12;
  for (int i = 0; i < 64; ++i) {
    double r, g, b;
    RelevanceColour(i / 63.0, &r, &g, &b);
    cairo_set_source_rgb(cr, r, g, b);
    cairo_rectangle(cr, lx + lw * i / 64.0, ly, lw / 64.0 + 0.5, lh);
    cairo_fill(cr);
  }
  cairo_set_source_rgb(cr, 0, 0, 0);
  cairo_set_line_width(cr, 1);
  cairo_rectangle(cr, lx, ly, lw, lh);
  cairo_stroke(cr);
  cairo_select_font_face(cr, "sans-serif", CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_NORMAL);
  cairo_set_font_size(cr, 12);
  cairo_move_to(cr, lx, ly + lh + 14);
  cairo_show_text(cr, "low");
  cairo_move_to(cr, lx + lw - 24, ly + lh + 14);
  cairo_show_text(cr, "high");
  cairo_move_to(cr, lx, ly - 6);
  cairo_show_text(cr, fmt::format("relevance (top-{} shown)", shown.size()).c_str());
  const char* names[] = {"car", "truck/bus", "bicycle", "pedestrian"};
  for (int t = 0; t < scene::kNumAgentTypes; ++t) {
    double r, g, b;
    TypeColour(t, &r, &g, &b);
    const double x = o.width_px - 110, y = o.height_px - 80 + 16 * t;
    cairo_set_source_rgb(cr, r, g, b);
    cairo_rectangle(cr, x, y, 12, 10);
    cairo_fill(cr);
    cairo_set_source_rgb(cr, 0, 0, 0);
    cairo_move_to(cr, x + 18, y + 10);
    cairo_show_text(cr, names[t]);
  }
  if (!o.title.empty()) {
    cairo_set_font_size(cr, 15);
    cairo_move_to(cr, 12, 22);
    cairo_show_text(cr, o.title.c_str());
  }
  cairo_destroy(cr);
  const cairo_status_t st = cairo_surface_write_to_png(surf, path.c_str());
  cairo_surface_destroy(surf);
  if (st != CAIRO_STATUS_SUCCESS) return Status::IoError(fmt::format("{}: cannot write PNG ({})", path, cairo_status_to_string(st)));
  return Status::Ok();
}

}  // namespace rdar::eval
