# Helpers to declare one small target per component, its test beside it (LevelDB's leveldb_test()).
include_guard(GLOBAL)

# rdar_library(NAME SOURCES ... DEPS ...): a static library whose headers are included as
# "<dir>/<file>.h" relative to the repository root.
function(rdar_library name)
  cmake_parse_arguments(A "" "" "SOURCES;DEPS" ${ARGN})
  add_library(${name} STATIC ${A_SOURCES})
  target_include_directories(${name} PUBLIC ${PROJECT_SOURCE_DIR} ${PROJECT_BINARY_DIR})
  target_link_libraries(${name} PUBLIC ${A_DEPS})
endfunction()

# rdar_test(NAME SOURCES ... DEPS ... [LABELS ...] [TIMEOUT s]): a GoogleTest binary registered with
# CTest (one CTest entry per binary; gtest output shows each case). No-op without tests.
function(rdar_test name)
  if(NOT RDAR_BUILD_TESTS)
    return()
  endif()
  cmake_parse_arguments(A "" "TIMEOUT" "SOURCES;DEPS;LABELS" ${ARGN})
  add_executable(${name} ${A_SOURCES})
  target_link_libraries(${name} PRIVATE ${A_DEPS} GTest::gtest GTest::gtest_main Threads::Threads)
  target_compile_definitions(${name} PRIVATE
    RDAR_SOURCE_DIR="${PROJECT_SOURCE_DIR}" RDAR_BINARY_DIR="${PROJECT_BINARY_DIR}"
    RDAR_SHARED_DIR="${RDAR_SHARED_DIR}")
  add_test(NAME ${name} COMMAND ${name})
  if(NOT A_TIMEOUT)
    set(A_TIMEOUT 300)
  endif()
  set_tests_properties(${name} PROPERTIES TIMEOUT ${A_TIMEOUT}
    ENVIRONMENT "RDAR_LOG_LEVEL=warn;SUMO_HOME=/usr/share/sumo")
  if(A_LABELS)
    set_tests_properties(${name} PROPERTIES LABELS "${A_LABELS}")
  endif()
endfunction()

# rdar_bench(NAME SOURCES ... DEPS ...): a benchmark binary under tests/bench (not run by ctest;
# run all with `deploy/bench.sh`).
function(rdar_bench name)
  if(NOT RDAR_BUILD_TESTS)
    return()
  endif()
  cmake_parse_arguments(A "" "" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${A_SOURCES})
  target_link_libraries(${name} PRIVATE ${A_DEPS} Threads::Threads)
  target_compile_definitions(${name} PRIVATE
    RDAR_SOURCE_DIR="${PROJECT_SOURCE_DIR}" RDAR_BINARY_DIR="${PROJECT_BINARY_DIR}"
    RDAR_SHARED_DIR="${RDAR_SHARED_DIR}")
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bench)
endfunction()

# rdar_service(NAME SOURCES ... DEPS ...): a service binary, output to build/bin.
function(rdar_service name)
  cmake_parse_arguments(A "" "" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${A_SOURCES})
  target_link_libraries(${name} PRIVATE ${A_DEPS} Threads::Threads)
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)
endfunction()
