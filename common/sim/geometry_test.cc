// Geometry of event detection: box overlap, drivable area, stop-line crossing, ego frame.
#include "common/sim/geometry.h"

#include <cmath>

#include <gtest/gtest.h>

#include "common/sim/ego_model.h"

namespace rdar::sim {
namespace {

TEST(Geometry, BoxOverlapAxisAlignedAndRotated) {
  OrientedBox a{{0, 0}, 0, 4, 2};
  EXPECT_TRUE(BoxesOverlap(a, {{3.9, 0}, 0, 4, 2}));
  EXPECT_FALSE(BoxesOverlap(a, {{4.1, 0}, 0, 4, 2}));
  EXPECT_FALSE(BoxesOverlap(a, {{0, 2.05}, 0, 4, 2}));
  // A box rotated 45° whose corner pokes into a: centre at (2 + 0.7, 0), half-diagonal 1.41.
  EXPECT_TRUE(BoxesOverlap(a, {{2.0 + 1.3, 0}, M_PI / 4, 2, 2}));
  EXPECT_FALSE(BoxesOverlap(a, {{2.0 + 1.5, 0}, M_PI / 4, 2, 2}));
  // Separated only along the rotated box's axis: their bounding boxes overlap, SAT says no.
  EXPECT_FALSE(BoxesOverlap({{0, 0}, 0, 1, 1}, {{1.6, -1.6}, M_PI / 4, 8, 0.5}));
  EXPECT_TRUE(BoxesOverlap({{0, 0}, 0, 1, 1}, {{0.5, -0.5}, M_PI / 4, 8, 0.5}));
  // A pedestrian-sized box.
  EXPECT_TRUE(BoxesOverlap(a, {{2.1, 0.9}, 1.0, 0.3, 0.5}));
  EXPECT_FALSE(BoxesOverlap(a, {{2.4, 1.3}, 1.0, 0.3, 0.5}));
}

TEST(Geometry, EgoFrameTransformRoundTrip) {
  Frame f{{{10, 5}, M_PI / 2}};  // at (10,5) facing north
  const Vec2 l = f.ToLocal({10, 8});
  EXPECT_NEAR(l.x, 3, 1e-12);  // ahead
  EXPECT_NEAR(l.y, 0, 1e-12);
  const Vec2 r = f.ToLocal({7, 5});  // west of a north-facing ego = its left
  EXPECT_NEAR(r.x, 0, 1e-12);
  EXPECT_NEAR(r.y, 3, 1e-12);
  const Vec2 w = f.ToWorld(f.ToLocal({-3.5, 12.25}));
  EXPECT_NEAR(w.x, -3.5, 1e-12);
  EXPECT_NEAR(w.y, 12.25, 1e-12);
  EXPECT_NEAR(f.YawToLocal(M_PI), M_PI / 2, 1e-12);
  EXPECT_NEAR(SumoAngleToYaw(0), M_PI / 2, 1e-12);   // north
  EXPECT_NEAR(SumoAngleToYaw(90), 0, 1e-12);         // east
  EXPECT_NEAR(YawToSumoAngle(M_PI), 270, 1e-9);      // west
}

TEST(Geometry, PolylineProjectionAndResample) {
  Polyline p({{0, 0}, {10, 0}, {10, 10}});
  EXPECT_DOUBLE_EQ(p.length(), 20);
  auto pr = p.Project({5, 1});
  EXPECT_NEAR(pr.s, 5, 1e-12);
  EXPECT_NEAR(pr.lateral, 1, 1e-12);  // left of eastward
  pr = p.Project({11, 5});
  EXPECT_NEAR(pr.s, 15, 1e-12);
  EXPECT_NEAR(pr.lateral, -1, 1e-12);  // right of northward
  // Windowed projection ignores the far branch.
  pr = p.Project({9, 9}, 0, 8);
  EXPECT_LE(pr.s, 10);
  const auto pts = p.Resample(0, 20, 5);
  ASSERT_EQ(pts.size(), 5u);
  EXPECT_NEAR(pts[2].x, 10, 1e-12);
  EXPECT_NEAR(pts[3].y, 5, 1e-12);
}

TEST(Geometry, StopLineCrossing) {
  EXPECT_TRUE(CrossedLine(9.0, 10.0, 10.0));
  EXPECT_TRUE(CrossedLine(9.9, 12.0, 10.0));
  EXPECT_FALSE(CrossedLine(10.0, 12.0, 10.0));  // already past at the previous step
  EXPECT_FALSE(CrossedLine(8.0, 9.99, 10.0));
}

// A car whose front and rear follow a connection that turns by 135° within 3.7 m (as on OSM
// junctions: a_lane → short internal lane → b_lane) swings its rear out of the lanes; the swept
// boxes hold every pose of that drive (checked at 5 cm steps, finer than the 25 cm sampling),
// and a straight connection needs none.
TEST(Geometry, SweptBoxesHoldACarOnASharpConnection) {
  const double L = 4.5, W = 1.8, tol = 0.3;
  const double in = 215 * M_PI / 180, out = -10 * M_PI / 180;
  const Vec2 j{0, 0};
  const Vec2 a0 = j - Vec2{std::cos(in), std::sin(in)} * 30.0;
  const Vec2 j2 = j + Vec2{3.67, -0.63};
  const Vec2 b1 = j2 + Vec2{std::cos(out), std::sin(out)} * 30.0;
  DrivableArea area(20.0, tol);
  area.AddLane({a0, j}, 3.2);
  area.AddLane({j, j2}, 3.2);
  area.AddLane({j2, b1}, 3.2);
  const Polyline path({a0, j, j2, b1});
  auto pose_box = [&](double s) {
    const Vec2 f = path.PointAt(s), r = path.PointAt(s - L), d = f - r;
    const double yaw = std::atan2(d.y, d.x);
    return OrientedBox{f - Vec2{std::cos(yaw), std::sin(yaw)} * (L / 2), yaw, L, W};
  };
  int outside = 0;
  for (double s = L; s <= path.length(); s += 0.05) outside += !area.ContainsBox(pose_box(s));
  ASSERT_GT(outside, 10) << "the sharp turn should swing the rear out of the lanes";
  const auto boxes = SweptBoxesOutside(path, L, W, 0.25, tol, area);
  ASSERT_FALSE(boxes.empty());
  for (const auto& b : boxes) {
    ASSERT_EQ(b.size(), 4u);
    area.AddPolygon(b);
  }
  for (double s = L; s <= path.length(); s += 0.05) EXPECT_TRUE(area.ContainsBox(pose_box(s))) << "front at s = " << s;
  EXPECT_TRUE(SweptBoxesOutside(path, L, W, 0.25, tol, area).empty()) << "nothing left to add";
  // Straight: the lane holds the car everywhere.
  DrivableArea straight(20.0, tol);
  straight.AddLane({{0, 0}, {40, 0}}, 3.2);
  EXPECT_TRUE(SweptBoxesOutside(Polyline({{0, 0}, {40, 0}}), L, W, 0.25, tol, straight).empty());
  // A path shorter than the car: nothing to sweep.
  EXPECT_TRUE(SweptBoxesOutside(Polyline({{0, 0}, {3, 0}}), L, W, 0.25, tol, straight).empty());
}

TEST(Geometry, DrivableAreaLanesAndJunctions) {
  DrivableArea d(20.0, 0.2);
  d.AddLane({{0, 0}, {100, 0}}, 3.2);
  d.AddPolygon({{100, -10}, {120, -10}, {120, 10}, {100, 10}});
  EXPECT_TRUE(d.Contains({50, 1.7}));    // within 1.6 + 0.2
  EXPECT_FALSE(d.Contains({50, 1.9}));
  EXPECT_TRUE(d.Contains({110, 9}));     // junction
  EXPECT_FALSE(d.Contains({130, 0}));
  EXPECT_TRUE(d.ContainsBox({{50, 0}, 0, 4.5, 1.8}));
  EXPECT_FALSE(d.ContainsBox({{50, 1.0}, 0, 4.5, 1.8}));  // left corners at y = 1.9
  EXPECT_FALSE(d.ContainsBox({{50, 0}, M_PI / 2, 4.5, 1.8}));  // across the lane: front out
}

TEST(Geometry, BoxGridNearAndAt) {
  BoxGrid g(10.0);
  g.Add(0, 0, 0, 5, 5);      // one cell
  g.Add(1, -15, -1, 25, 1);  // a long thin box over cells x -2..2, y -1..0
  g.Add(2, 100, 100, 101, 101);
  std::vector<int> near;
  g.Near({2, 2}, 1, &near);
  EXPECT_EQ(near, (std::vector<int>{0, 1}));  // sorted, each once; the grid's candidates, not a distance test
  g.Near({24, 0.5}, 0.1, &near);
  EXPECT_EQ(near, (std::vector<int>{1}));
  g.Near({50, 50}, 45, &near);  // cells 0..9 in both axes: 0 in cell (0, 0), 1 in (0..2, 0), 2 in (10, 10) is out
  EXPECT_EQ(near, (std::vector<int>{0, 1}));
  ASSERT_NE(g.At({3, 3}), nullptr);
  EXPECT_EQ(*g.At({3, 3}), (std::vector<int>{0, 1}));
  ASSERT_NE(g.At({-12, -0.5}), nullptr);
  EXPECT_EQ(*g.At({-12, -0.5}), (std::vector<int>{1}));
  EXPECT_EQ(g.At({55, 55}), nullptr);
  g.Clear();
  EXPECT_EQ(g.At({3, 3}), nullptr);
}

TEST(EgoModel, StepAndInverseAgree) {
  EgoOptions o;
  EgoKinematics s;
  s.centre = {{0, 0}, 0.3};
  s.speed = 8;
  const Action a{1.5, 0.05};
  const EgoKinematics n = StepEgo(s, a, 0.2, o);
  EXPECT_NEAR(n.speed, 8.3, 1e-12);
  const double d = (8 + 8.3) / 2 * 0.2;
  EXPECT_NEAR(n.centre.yaw, 0.3 + 0.05 * d, 1e-12);
  // Chord length of an arc of length d and curvature k.
  EXPECT_NEAR((n.centre.p - s.centre.p).norm(), 2 / 0.05 * std::sin(0.05 * d / 2), 1e-9);
  const Action inv = InverseEgo(s, n, 0.2);
  EXPECT_NEAR(inv.accel, a.accel, 1e-9);
  EXPECT_NEAR(inv.curvature, a.curvature, 1e-9);
  // No reverse: braking from 1 m/s at -10 stops at 0.
  s.speed = 1;
  EXPECT_DOUBLE_EQ(StepEgo(s, {-10, 0}, 0.2, o).speed, 0.0);
}

TEST(EgoModel, ActionChecks) {
  EgoOptions o;
  EXPECT_TRUE(o.CheckAction({1, 0.1}).ok());
  EXPECT_TRUE(o.CheckAction({std::nan(""), 0}).IsInvalidArgument());
  EXPECT_TRUE(o.CheckAction({0, INFINITY}).IsInvalidArgument());
  EXPECT_TRUE(o.CheckAction({50, 0}).IsInvalidArgument());
  EXPECT_TRUE(o.CheckAction({0, 0.6}).IsInvalidArgument());
}

}  // namespace
}  // namespace rdar::sim
