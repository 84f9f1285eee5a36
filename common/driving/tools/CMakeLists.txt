# π^D tools: record behaviour-cloning data, train, closed-loop quality report.
rdar_library(rdar_driving_tool_util SOURCES tool_util.cc DEPS rdar_driving)
rdar_service(rdar_drive_train SOURCES rdar_drive_train.cc DEPS rdar_driving_tool_util CLI11::CLI11)
if(RDAR_WITH_SUMO)
  rdar_service(rdar_drive_record SOURCES rdar_drive_record.cc DEPS rdar_driving_tool_util rdar_sim_sumo CLI11::CLI11 rdar_sumo_malloc)
  rdar_service(rdar_drive_report SOURCES rdar_drive_report.cc DEPS rdar_driving_tool_util rdar_sim_sumo CLI11::CLI11 rdar_sumo_malloc)
endif()
