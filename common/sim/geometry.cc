#include "common/sim/geometry.h"

#include <algorithm>

namespace rdar::sim {

double WrapAngle(double a) {
  a = std::fmod(a + M_PI, 2 * M_PI);
  if (a <= 0) a += 2 * M_PI;
  return a - M_PI;
}

Vec2 Frame::ToLocal(const Vec2& w) const { return RotToLocal(w - origin.p); }
Vec2 Frame::RotToLocal(const Vec2& v) const {
  const double c = std::cos(origin.yaw), s = std::sin(origin.yaw);
  return {c * v.x + s * v.y, -s * v.x + c * v.y};
}
Vec2 Frame::ToWorld(const Vec2& l) const {
  const double c = std::cos(origin.yaw), s = std::sin(origin.yaw);
  return {origin.p.x + c * l.x - s * l.y, origin.p.y + s * l.x + c * l.y};
}

void OrientedBox::Corners(Vec2 out[4]) const {
  const Vec2 f(std::cos(yaw), std::sin(yaw)), l(-std::sin(yaw), std::cos(yaw));
  const double hl = length / 2, hw = width / 2;
  out[0] = centre + f * hl + l * hw;
  out[1] = centre - f * hl + l * hw;
  out[2] = centre - f * hl - l * hw;
  out[3] = centre + f * hl - l * hw;
}

bool BoxesOverlap(const OrientedBox& a, const OrientedBox& b) {
  Vec2 ca[4], cb[4];
  a.Corners(ca);
  b.Corners(cb);
  const Vec2 axes[4] = {{std::cos(a.yaw), std::sin(a.yaw)}, {-std::sin(a.yaw), std::cos(a.yaw)},
                        {std::cos(b.yaw), std::sin(b.yaw)}, {-std::sin(b.yaw), std::cos(b.yaw)}};
  for (const Vec2& ax : axes) {
    double amin = 1e300, amax = -1e300, bmin = 1e300, bmax = -1e300;
    for (int i = 0; i < 4; ++i) {
      const double pa = ca[i].dot(ax), pb = cb[i].dot(ax);
      amin = std::min(amin, pa); amax = std::max(amax, pa);
      bmin = std::min(bmin, pb); bmax = std::max(bmax, pb);
    }
    if (amax < bmin || bmax < amin) return false;
  }
  return true;
}

bool PointInPolygon(const Vec2& p, const std::vector<Vec2>& poly) {
  bool in = false;
  const size_t n = poly.size();
  for (size_t i = 0, j = n - 1; i < n; j = i++) {
    const Vec2& a = poly[i];
    const Vec2& b = poly[j];
    if ((a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x) in = !in;
  }
  return in;
}

double PointSegmentDistance(const Vec2& p, const Vec2& a, const Vec2& b) {
  const Vec2 ab = b - a;
  const double l2 = ab.dot(ab);
  double t = l2 > 0 ? (p - a).dot(ab) / l2 : 0.0;
  t = std::clamp(t, 0.0, 1.0);
  return (p - (a + ab * t)).norm();
}

Polyline::Polyline(std::vector<Vec2> pts) {
  for (const Vec2& p : pts) Append(p);
}

void Polyline::Append(const Vec2& p) {
  if (!pts_.empty()) {
    const double d = (p - pts_.back()).norm();
    if (d < 0.01) return;
    s_.push_back(s_.back() + d);
  } else {
    s_.push_back(0.0);
  }
  pts_.push_back(p);
}

size_t Polyline::SegmentAt(double s) const {
  // Index i of the segment [i, i+1] containing s.
  auto it = std::upper_bound(s_.begin(), s_.end(), s);
  size_t i = it == s_.begin() ? 0 : static_cast<size_t>(it - s_.begin()) - 1;
  return std::min(i, pts_.size() - 2);
}

Vec2 Polyline::PointAt(double s) const {
  if (pts_.empty()) return {};
  if (pts_.size() == 1) return pts_[0];
  s = std::clamp(s, 0.0, length());
  const size_t i = SegmentAt(s);
  const double seg = s_[i + 1] - s_[i];
  const double t = seg > 0 ? (s - s_[i]) / seg : 0.0;
  return pts_[i] + (pts_[i + 1] - pts_[i]) * t;
}

double Polyline::HeadingAt(double s) const {
  if (pts_.size() < 2) return 0.0;
  const size_t i = SegmentAt(std::clamp(s, 0.0, length()));
  const Vec2 d = pts_[i + 1] - pts_[i];
  return std::atan2(d.y, d.x);
}

Polyline::Projection Polyline::Project(const Vec2& p, double s_lo, double s_hi) const {
  Projection best;
  for (size_t i = 0; i + 1 < pts_.size(); ++i) {
    if (s_[i + 1] < s_lo || s_[i] > s_hi) continue;
    const Vec2 a = pts_[i], ab = pts_[i + 1] - pts_[i];
    const double l2 = ab.dot(ab);
    double t = l2 > 0 ? (p - a).dot(ab) / l2 : 0.0;
    // Beyond the ends the projection extends the first/last segment (arc length < 0 or > length).
    if (i != 0) t = std::max(t, 0.0);
    if (i + 2 != pts_.size()) t = std::min(t, 1.0);
    const Vec2 q = a + ab * t;
    const double d = (p - q).norm();
    if (d < best.distance) {
      best.distance = d;
      best.s = s_[i] + t * std::sqrt(l2);
      best.lateral = ab.cross(p - a) / std::max(std::sqrt(l2), 1e-12);
    }
  }
  return best;
}

std::vector<Vec2> Polyline::Resample(double s0, double s1, int n) const {
  std::vector<Vec2> out;
  out.reserve(n);
  for (int i = 0; i < n; ++i) out.push_back(PointAt(n == 1 ? s0 : s0 + (s1 - s0) * i / (n - 1)));
  return out;
}

void DrivableArea::AddLane(const std::vector<Vec2>& c, double width_m) {
  ++num_lanes_;
  for (size_t i = 0; i + 1 < c.size(); ++i) {
    const int idx = static_cast<int>(segs_.size());
    segs_.push_back({c[i], c[i + 1], width_m / 2});
    const double r = width_m / 2 + tol_;
    seg_grid_.Add(idx, std::min(c[i].x, c[i + 1].x) - r, std::min(c[i].y, c[i + 1].y) - r, std::max(c[i].x, c[i + 1].x) + r,
                  std::max(c[i].y, c[i + 1].y) + r);
  }
}

void DrivableArea::AddPolygon(const std::vector<Vec2>& poly) {
  if (poly.size() < 3) return;
  const int idx = static_cast<int>(polys_.size());
  polys_.push_back(poly);
  double xmin = 1e300, xmax = -1e300, ymin = 1e300, ymax = -1e300;
  for (const Vec2& p : poly) {
    xmin = std::min(xmin, p.x); xmax = std::max(xmax, p.x);
    ymin = std::min(ymin, p.y); ymax = std::max(ymax, p.y);
  }
  poly_grid_.Add(idx, xmin, ymin, xmax, ymax);
}

bool DrivableArea::Contains(const Vec2& p) const {
  if (const std::vector<int>* segs = seg_grid_.At(p))
    for (int i : *segs) {
      const Seg& s = segs_[i];
      if (PointSegmentDistance(p, s.a, s.b) <= s.half_width + tol_) return true;
    }
  if (const std::vector<int>* polys = poly_grid_.At(p))
    for (int i : *polys)
      if (PointInPolygon(p, polys_[i])) return true;
  return false;
}

bool DrivableArea::ContainsBox(const OrientedBox& b) const {
  if (!Contains(b.centre)) return false;
  Vec2 c[4];
  b.Corners(c);
  for (const Vec2& p : c)
    if (!Contains(p)) return false;
  return true;
}

std::vector<std::vector<Vec2>> SweptBoxesOutside(const Polyline& path, double length_m, double width_m, double step_m, double margin_m,
                                                 const DrivableArea& area) {
  std::vector<std::vector<Vec2>> out;
  if (path.empty() || step_m <= 0 || path.length() < length_m) return out;
  for (double s = length_m;; s = std::min(s + step_m, path.length())) {
    const Vec2 front = path.PointAt(s), rear = path.PointAt(s - length_m);
    const Vec2 d = front - rear;
    const double yaw = d.norm() > 1e-6 ? std::atan2(d.y, d.x) : path.HeadingAt(s);
    const Vec2 dir{std::cos(yaw), std::sin(yaw)};
    const OrientedBox box{front - dir * (length_m / 2), yaw, length_m, width_m};
    if (!area.ContainsBox(box)) {
      const OrientedBox grown{box.centre, yaw, length_m + 2 * margin_m, width_m + 2 * margin_m};
      Vec2 c[4];
      grown.Corners(c);
      out.push_back({c[0], c[1], c[2], c[3]});
    }
    if (s >= path.length()) break;
  }
  return out;
}

void BoxGrid::Add(int idx, double x0, double y0, double x1, double y1) {
  for (int64_t ix = CellOf(x0); ix <= CellOf(x1); ++ix)
    for (int64_t iy = CellOf(y0); iy <= CellOf(y1); ++iy) {
      auto& v = cells_[Key(ix, iy)];
      if (v.empty() || v.back() != idx) v.push_back(idx);
    }
}

void BoxGrid::Near(const Vec2& p, double r, std::vector<int>* out) const {
  out->clear();
  for (int64_t ix = CellOf(p.x - r); ix <= CellOf(p.x + r); ++ix)
    for (int64_t iy = CellOf(p.y - r); iy <= CellOf(p.y + r); ++iy)
      if (auto it = cells_.find(Key(ix, iy)); it != cells_.end()) out->insert(out->end(), it->second.begin(), it->second.end());
  std::sort(out->begin(), out->end());
  out->erase(std::unique(out->begin(), out->end()), out->end());
}

}  // namespace rdar::sim
