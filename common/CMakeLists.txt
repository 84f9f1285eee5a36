# Core libraries: no DDS in any of them except transport/.
rdar_library(rdar_core SOURCES core/status.cc core/log.cc core/config.cc core/checksum.cc core/files.cc core/affinity.cc core/weights.cc core/malloc_info.cc
  DEPS yaml-cpp spdlog::spdlog fmt::fmt xxhash nlohmann_json::nlohmann_json)
rdar_test(core_test SOURCES core/core_test.cc DEPS rdar_core)

rdar_library(rdar_scene SOURCES scene/scene_spec.cc scene/features.cc DEPS rdar_core)
rdar_test(scene_test SOURCES scene/scene_test.cc DEPS rdar_scene)

# Each component adds itself here when it exists.
foreach(sub plot nn rl sim driving transport testing service eval)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${sub}/CMakeLists.txt)
    add_subdirectory(${sub})
  endif()
endforeach()
