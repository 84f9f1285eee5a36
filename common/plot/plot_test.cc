#include <cstdio>
#include <fstream>

#include <gtest/gtest.h>

#include <cairo/cairo.h>

#include "common/plot/plot.h"

namespace rdar::plot {
namespace {

TEST(Plot, WritesPngWithDrawnSeries) {
  Figure f;
  f.title = "test";
  Panel p;
  p.title = "loss";
  p.x_label = "step";
  p.y_label = "value";
  Series s{"train", {0, 1, 2, 3}, {3, 2, 1.5, 1}, {}, {}};
  p.series.push_back(s);
  f.panels.push_back(p);
  const std::string path = ::testing::TempDir() + "/plot_test.png";
  ASSERT_TRUE(WritePng(f, path).ok());
  cairo_surface_t* img = cairo_image_surface_create_from_png(path.c_str());
  ASSERT_EQ(cairo_surface_status(img), CAIRO_STATUS_SUCCESS);
  EXPECT_EQ(cairo_image_surface_get_width(img), f.panel_width);
  // The series colour must appear in the picture: count pixels of palette colour 0.
  double r, g, b;
  SeriesColour(0, &r, &g, &b);
  const int w = cairo_image_surface_get_width(img), h = cairo_image_surface_get_height(img);
  const int stride = cairo_image_surface_get_stride(img);
  const unsigned char* data = cairo_image_surface_get_data(img);
  int hits = 0;
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const unsigned char* px = data + y * stride + 4 * x;  // BGRx
      if (std::abs(px[2] - int(r * 255)) < 8 && std::abs(px[1] - int(g * 255)) < 8 && std::abs(px[0] - int(b * 255)) < 8) ++hits;
    }
  }
  cairo_surface_destroy(img);
  EXPECT_GT(hits, 100);
}

TEST(Plot, RejectsBadInput) {
  Figure f;
  EXPECT_TRUE(WritePng(f, "/tmp/x.png").IsInvalidArgument());
  Panel p;
  p.series.push_back(Series{"bad", {0, 1}, {1}, {}, {}});
  f.panels.push_back(p);
  EXPECT_TRUE(WritePng(f, "/tmp/x.png").IsInvalidArgument());
  f.panels[0].series[0].y.push_back(2);
  EXPECT_TRUE(WritePng(f, "/nonexistent_dir/x.png").IsIoError());
}

}  // namespace
}  // namespace rdar::plot
