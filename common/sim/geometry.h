// Plane geometry for the simulator's own event detection: oriented boxes and their
// overlap (separating axes), polylines with arc length and projection, point-in-polygon, the
// ego-frame transform, and the drivable area (car lanes + junction shapes) with a grid index.
// Plain values and const queries; a built DrivableArea may be queried from several threads.
#pragma once

#include <cmath>
#include <cstdint>
#include <unordered_map>
#include <vector>

namespace rdar::sim {

struct Vec2 {
  double x = 0, y = 0;
  Vec2() = default;
  Vec2(double x_, double y_) : x(x_), y(y_) {}
  Vec2 operator+(const Vec2& o) const { return {x + o.x, y + o.y}; }
  Vec2 operator-(const Vec2& o) const { return {x - o.x, y - o.y}; }
  Vec2 operator*(double s) const { return {x * s, y * s}; }
  double dot(const Vec2& o) const { return x * o.x + y * o.y; }
  double cross(const Vec2& o) const { return x * o.y - y * o.x; }
  double norm() const { return std::hypot(x, y); }
};

// Wraps an angle to (-pi, pi].
double WrapAngle(double a);

// SUMO angle (degrees, 0 = north, clockwise) <-> math yaw (radians, 0 = east, counter-clockwise).
inline double SumoAngleToYaw(double deg) { return WrapAngle((90.0 - deg) * M_PI / 180.0); }
inline double YawToSumoAngle(double yaw) {
  double d = 90.0 - yaw * 180.0 / M_PI;
  d = std::fmod(d, 360.0);
  return d < 0 ? d + 360.0 : d;
}

// A pose in the world: position and heading (math yaw).
struct Pose {
  Vec2 p;
  double yaw = 0;
};

// The transform into a frame at `origin` (x forward along origin.yaw, y to its left).
struct Frame {
  Pose origin;
  Vec2 ToLocal(const Vec2& w) const;
  Vec2 ToWorld(const Vec2& l) const;
  // A world direction (vector) expressed in the frame (rotation only).
  Vec2 RotToLocal(const Vec2& v) const;
  double YawToLocal(double yaw) const { return WrapAngle(yaw - origin.yaw); }
};

// A rectangle centred at `centre`, `length` along its heading, `width` across.
struct OrientedBox {
  Vec2 centre;
  double yaw = 0;
  double length = 0;
  double width = 0;
  // Corners counter-clockwise starting front-left.
  void Corners(Vec2 out[4]) const;
};

// True when the two boxes overlap (separating-axis theorem; touching counts as overlap).
bool BoxesOverlap(const OrientedBox& a, const OrientedBox& b);

// Even-odd point-in-polygon (polygon given as a closed or open ring).
bool PointInPolygon(const Vec2& p, const std::vector<Vec2>& poly);

// Distance from p to segment ab.
double PointSegmentDistance(const Vec2& p, const Vec2& a, const Vec2& b);

// A polyline with cumulative arc length.
class Polyline {
 public:
  Polyline() = default;
  explicit Polyline(std::vector<Vec2> pts);
  void Append(const Vec2& p);  // skips a point closer than 1 cm to the last one
  const std::vector<Vec2>& points() const { return pts_; }
  double length() const { return s_.empty() ? 0.0 : s_.back(); }
  bool empty() const { return pts_.size() < 2; }
  // Point and heading at arc length s (clamped to [0, length]).
  Vec2 PointAt(double s) const;
  double HeadingAt(double s) const;
  // Projection of p onto the polyline: arc length and signed lateral offset (left positive).
  // When `s_lo`/`s_hi` are given only segments overlapping that arc-length window are searched
  // (keeps a projection from jumping to another branch of a self-crossing route).
  struct Projection {
    double s = 0;
    double lateral = 0;
    double distance = 1e300;
  };
  Projection Project(const Vec2& p, double s_lo = -1e300, double s_hi = 1e300) const;
  // `n` points evenly spaced on [s0, s1].
  std::vector<Vec2> Resample(double s0, double s1, int n) const;

 private:
  size_t SegmentAt(double s) const;
  std::vector<Vec2> pts_;
  std::vector<double> s_;
};

// True when the arc-length coordinate moved across `s_line` this step (prev < s_line <= now).
inline bool CrossedLine(double s_prev, double s_now, double s_line) { return s_prev < s_line && s_now >= s_line; }

// A uniform grid of square cells indexing items (ints) by the boxes they cover, for coarse
// "what may be near this point" queries (callers check distances). Add is not thread-safe; Near
// (const) may run from several threads once the grid is built.
class BoxGrid {
 public:
  explicit BoxGrid(double cell_m) : cell_(cell_m) {}
  // Item `idx` covers [x0, x1] × [y0, y1] (added again with another box, it covers both).
  void Add(int idx, double x0, double y0, double x1, double y1);
  // Every item in a cell that meets [p − r, p + r]², sorted, each once.
  void Near(const Vec2& p, double r, std::vector<int>* out) const;
  // The items of the cell that holds p, in the order added (nullptr: none). Allocates nothing.
  const std::vector<int>* At(const Vec2& p) const {
    const auto it = cells_.find(Key(CellOf(p.x), CellOf(p.y)));
    return it == cells_.end() ? nullptr : &it->second;
  }
  void Clear() { cells_.clear(); }

 private:
  static int64_t Key(int64_t ix, int64_t iy) { return (ix << 32) ^ (iy & 0xffffffff); }
  int64_t CellOf(double v) const { return static_cast<int64_t>(std::floor(v / cell_)); }
  double cell_;
  std::unordered_map<int64_t, std::vector<int>> cells_;
};

// The drivable area: the union of car lanes (a point within half the lane width plus a tolerance
// of its centreline) and junction polygons. Two BoxGrids index the segments and the polygons.
// Adding is not thread-safe; the const queries may run from several threads once it is built.
class DrivableArea {
 public:
  explicit DrivableArea(double cell_m = 20.0, double tolerance_m = 0.3) : tol_(tolerance_m), seg_grid_(cell_m), poly_grid_(cell_m) {}
  void AddLane(const std::vector<Vec2>& centreline, double width_m);
  void AddPolygon(const std::vector<Vec2>& polygon);
  bool Contains(const Vec2& p) const;
  // Centre and four corners of the box all inside.
  bool ContainsBox(const OrientedBox& b) const;
  double tolerance() const { return tol_; }
  size_t num_lanes() const { return num_lanes_; }

 private:
  struct Seg {
    Vec2 a, b;
    double half_width;
  };
  double tol_;
  size_t num_lanes_ = 0;
  std::vector<Seg> segs_;
  std::vector<std::vector<Vec2>> polys_;
  BoxGrid seg_grid_, poly_grid_;
};

// The boxes a car's body sweeps where the area does not hold it, when its front follows `path`
// and its rear follows the same path `length_m` behind (how SUMO moves a vehicle through a
// junction: on the lane centrelines, the body turned from rear to front). For every `step_m` of
// front travel from `length_m` to the path's end, the box of that pose that `area` does not
// contain (centre and corners, as ContainsBox) is returned as its corner ring, grown by `margin_m`
// on every side. A sharp turn on a short internal lane (OSM junctions) swings the rear out of the
// lane and junction shapes; these boxes are what the drivable area must add for a car to drive it.
std::vector<std::vector<Vec2>> SweptBoxesOutside(const Polyline& path, double length_m, double width_m, double step_m, double margin_m,
                                                 const DrivableArea& area);

}  // namespace rdar::sim
