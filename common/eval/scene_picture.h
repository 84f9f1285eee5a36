// Top-down scene pictures like the paper's Fig. 1 and Fig. 5, drawn with cairo from the scene
// tensors alone (ego frame, so any simulator works): lane centrelines with their width (car lanes
// grey, bike lanes green, sidewalks/crossings light), the route, agents as oriented boxes coloured
// by type, the ego in black, and the top-k agents marked with a dot coloured by relevance rank
// (red = highest score … light blue = lowest among the shown) with a colour-scale legend.
// Plain functions; each call creates its own cairo surface, so distinct files may be drawn from
// different threads.
#pragma once

#include <string>
#include <vector>

#include "common/core/status.h"
#include "common/eval/scorer.h"
#include "common/scene/scene_spec.h"

namespace rdar::eval {

struct PictureOptions {
  int width_px = 800, height_px = 800;
  double view_m = 60.0;     // half-width of the square view around the ego, m
  double forward_m = 15.0;  // the view is centred this far ahead of the ego (m)
  std::string title;        // drawn at the top (e.g. "closest, k = 10, step 12")
};

// Colour of relevance t ∈ [0, 1] (1 = highest): red → orange → light blue.
void RelevanceColour(double t, double* r, double* g, double* b);

// Writes one PNG. `scores` (NaN on absent slots) and `visible` (the shown slots) may be empty (no
// dots). The dot colour is the score normalised over the visible agents (min → light blue, max →
// red; all equal → mid-scale). Small red/yellow discs at lane ends are signal states. IoError on write.
Status WriteScenePng(const scene::SceneSpec& spec, const scene::Scene& scene, const SlotScores& scores,
                     const std::vector<int>& visible, const PictureOptions& options, const std::string& path);

}  // namespace rdar::eval
