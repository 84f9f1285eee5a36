# Support for multi-process tests (child processes, free domain ids, temp dirs).
rdar_library(rdar_testing SOURCES testing.cc DEPS rdar_transport)
target_compile_definitions(rdar_testing PRIVATE RDAR_BINARY_DIR="${PROJECT_BINARY_DIR}")
# Hand-built synthetic scenes (tests; the report's complexity timings). No gtest, no DDS.
rdar_library(rdar_test_scenes SOURCES scenes.cc DEPS rdar_scene)
