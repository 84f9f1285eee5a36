// What the simulator was doing when the process aborts: SUMO's assertions (Debian's build keeps
// them, sumo.md) call abort() from inside libsumo, which no exception handler sees, so the process
// log would end with the bare assertion text. The simulator records its episode context here
// (scenario, seed, phase, step, SUMO time, the ego's pose and the pose last pushed into SUMO) and a
// SIGABRT handler writes it as one line to stderr (the process log) before the abort proceeds:
//   "sim: SIGABRT during step of scenario '<path>' seed 7 (policy ego): step 12, SUMO time 95.2 s,
//    ego centre (101.25, -3.50) yaw 1.571 rad speed 8.02 m/s, last moveToXY front (103.50, -3.50) angle 0.00 deg"
// Recording is plain stores into a fixed-size process-wide record (no allocation; a scenario path
// longer than the record is cut), cheap enough for every step; the handler uses only write(2).
// One thread records (the simulator's); the handler runs on the aborting thread.
#pragma once

#include <cstdint>
#include <string>

namespace rdar::sim {

enum class SimPhase { kIdle, kLoad, kWarmStart, kInsertEgo, kStep };

// Installs the SIGABRT handler once per process (later calls do nothing). After writing the line it
// hands the signal to the handler that was installed before it, if any, else returns, and abort()
// then ends the process as usual (SIGABRT, core dump). SumoSimulator::Create calls it.
void InstallAbortContextReport();

// The record (process-wide; the simulator calls these).
void RecordEpisodeStart(const std::string& scenario, uint64_t seed, bool policy_ego);
void RecordPhase(SimPhase phase);
// Before SUMO runs step `step` of the episode: the ego's state and the front-bumper pose given to
// moveToXY (SUMO angle in degrees; has_push false in log mode, where SUMO drives the ego).
struct StepRecord {
  int step = -1;
  double time_s = 0, x = 0, y = 0, yaw_rad = 0, speed_mps = 0;
  bool has_push = false;
  double push_x = 0, push_y = 0, push_angle_deg = 0;
};
void RecordStep(const StepRecord& step);

// The line the handler would write now (without its newline), for tests and logs.
std::string AbortContextLine();

}  // namespace rdar::sim
