# The rogue participant (a test tool, not a service), its malformed-sample library, the
# learner-core test under attack and the multi-process rogue tests (without and with security).
rdar_library(rdar_rogue_samples SOURCES rogue_samples.cc DEPS rdar_rl rdar_core)
add_executable(rdar_rogue rdar_rogue.cc)
target_link_libraries(rdar_rogue PRIVATE rdar_rogue_samples rdar_services_common rdar_unroll_msg rdar_msgconv CLI11::CLI11)
set_target_properties(rdar_rogue PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)
rdar_test(learner_rogue_test SOURCES learner_rogue_test.cc DEPS rdar_learner rdar_rogue_samples)
if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/rogue_test.cc)
  rdar_test(rogue_test SOURCES rogue_test.cc DEPS rdar_testing rdar_msgconv TIMEOUT 300)
  rdar_test(security_capture_test SOURCES capture_test.cc DEPS rdar_testing TIMEOUT 300)
endif()
