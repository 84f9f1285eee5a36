// Line plots to PNG with cairo: learning curves (monitor, π^D training) and metric-vs-k figures
// (evaluation report). A Figure holds one or more panels, each with named series; WritePng lays
// them out in a grid with axes, ticks, labels and a legend. Plain values; no shared state (cairo
// surfaces are created per call), so distinct figures may be drawn from different threads.
#pragma once

#include <string>
#include <vector>

#include "common/core/status.h"

namespace rdar::plot {

struct Series {
  std::string name;
  std::vector<double> x, y;
  // Optional symmetric/asymmetric error band (same length as y), e.g. 95 % CI bounds.
  std::vector<double> y_low, y_high;
};

struct Panel {
  std::string title, x_label, y_label;
  std::vector<Series> series;
  bool log_x = false;
};

struct Figure {
  std::string title;
  std::vector<Panel> panels;
  int columns = 2;
  int panel_width = 520, panel_height = 360;  // pixels
};

// Writes the figure as PNG. InvalidArgument when there is nothing to draw or series lengths
// differ; IoError when the file cannot be written.
Status WritePng(const Figure& fig, const std::string& path);

// Colour of series i (a fixed qualitative palette), as r, g, b in 0..1.
void SeriesColour(int i, double* r, double* g, double* b);

}  // namespace rdar::plot
