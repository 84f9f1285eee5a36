# Command-line tools.
if(RDAR_WITH_SUMO)
  rdar_service(rdar_scenarios SOURCES rdar_scenarios.cc DEPS rdar_sim_sumo CLI11::CLI11)
endif()
