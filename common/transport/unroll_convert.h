// Conversion between the Trajectory topic and the learner's rl::Unroll (field for field). The
// receiving side only copies here; the learner's ValidateUnroll decides whether it may train on
// the result. Pure functions; safe from any thread.
#pragma once

#include "common/rl/unroll.h"
#include "idl/rdar.h"

namespace rdar::transport {

void UnrollToMsg(const rl::Unroll& u, msg::Trajectory* out);
// Copies every field; scene sizes are not checked here (ValidateUnroll does, with reasons).
void UnrollFromMsg(const msg::Trajectory& m, rl::Unroll* out);
// Serialized size of a Trajectory in bytes (for bytes/s reports).
size_t TrajectoryBytes(const msg::Trajectory& m);

}  // namespace rdar::transport
