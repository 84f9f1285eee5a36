# RDAR — Reward-Driven Agent Relevance: a distributed multi-process C++ system over Fast DDS.
cmake_minimum_required(VERSION 3.22)
project(rdar VERSION 0.1.0 LANGUAGES CXX)

option(RDAR_BUILD_TESTS "Build the GoogleTest suites and benchmarks" ON)
option(RDAR_WITH_SUMO "Build the SUMO-backed simulator (needs libsumo)" ON)
# libFuzzer harnesses of every decoder of outside bytes (tests/fuzz; clang only, ASan + UBSan on
# every library of the tree; build only their targets: deploy/fuzz.sh).
option(RDAR_FUZZ "Build the libFuzzer harnesses with AddressSanitizer and UBSan (clang)" OFF)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
# -O2 with native-independent flags: CI machines are of one kind, but binaries may be copied.
set(CMAKE_CXX_FLAGS_RELEASE "-O2 -DNDEBUG")
add_compile_options(-Wall -Wextra -Wno-unused-parameter -Wno-missing-field-initializers)  # Options{a, b} leaves the rest at their defaults on purpose

# Eigen is 2-3x faster with AVX2+FMA than with the SSE2 baseline. Enabled when the build machine
# runs them (binaries are then for machines of that kind; -DRDAR_SIMD=OFF for portable ones).
option(RDAR_SIMD "Compile with -mavx2 -mfma when the build machine supports them" ON)
if(RDAR_SIMD)
  include(CheckCXXSourceRuns)
  set(CMAKE_REQUIRED_FLAGS "-mavx2 -mfma")
  check_cxx_source_runs("
    #include <immintrin.h>
    int main() {
      if (!__builtin_cpu_supports(\"avx2\") || !__builtin_cpu_supports(\"fma\")) return 1;
      __m256 a = _mm256_set1_ps(1.f), b = _mm256_fmadd_ps(a, a, a);
      return _mm256_cvtss_f32(b) == 2.f ? 0 : 1;
    }" RDAR_HAVE_AVX2_FMA)
  unset(CMAKE_REQUIRED_FLAGS)
  if(RDAR_HAVE_AVX2_FMA)
    add_compile_options(-mavx2 -mfma)
    message(STATUS "RDAR: AVX2 + FMA enabled")
  endif()
endif()

if(RDAR_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "RDAR_FUZZ=ON needs clang (e.g. -DCMAKE_CXX_COMPILER=clang++-14)")
  endif()
  # Every library is instrumented for coverage and sanitizers; only the harnesses link libFuzzer.
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined
                      -fno-omit-frame-pointer -gline-tables-only)
  add_link_options(-fsanitize=address,undefined)
  set(CMAKE_CXX_FLAGS_RELEASE "-O1")  # assertions on (Eigen's bounds checks included)
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(RdarHelpers)

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(yaml-cpp REQUIRED)
find_package(spdlog REQUIRED)
find_package(fmt REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 CONFIG REQUIRED)
find_package(Threads REQUIRED)
find_package(fastcdr REQUIRED)
find_package(fastrtps 2.9 REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(CAIRO REQUIRED IMPORTED_TARGET cairo)
# The monitor's Prometheus endpoint (Debian libcpp-httplib-dev).
pkg_check_modules(CPPHTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
if(RDAR_WITH_SUMO)
  find_package(SUMO CONFIG REQUIRED)
endif()

# The binaries that step SUMO (sim_worker, evaluator, rdar_eval, rdar_drive_record and the
# benchmarks that compare against bare SUMO) link rdar_sumo_malloc: gperftools' tcmalloc in place
# of glibc's malloc. SUMO allocates and frees per vehicle and step; on tcmalloc it steps 8-9 %
# faster (docs/throughput_2026-12-25e). The learner and actor stay on glibc's, which their Eigen
# products run faster on. common/core/malloc_info.h says at run time which one a process has.
option(RDAR_TCMALLOC "Link the SUMO-stepping binaries with tcmalloc (Debian libgoogle-perftools-dev)" ON)
add_library(rdar_sumo_malloc INTERFACE)
set(RDAR_SUMO_ON_TCMALLOC OFF)  # whether rdar_sumo_malloc links tcmalloc (sim_worker_process_test checks the worker's log)
if(RDAR_TCMALLOC)
  pkg_check_modules(TCMALLOC IMPORTED_TARGET libtcmalloc_minimal)
  if(TCMALLOC_FOUND)
    # No symbol of it is referenced: keep it even where the linker drops unreferenced libraries.
    target_link_libraries(rdar_sumo_malloc INTERFACE "-Wl,--push-state,--no-as-needed" PkgConfig::TCMALLOC "-Wl,--pop-state")
    set(RDAR_SUMO_ON_TCMALLOC ON)
    message(STATUS "RDAR: SUMO-stepping binaries on tcmalloc (${TCMALLOC_LINK_LIBRARIES})")
  else()
    message(WARNING "RDAR: libtcmalloc_minimal not found (deploy/setup.sh installs libgoogle-perftools-dev): "
                    "the SUMO-stepping binaries use glibc's malloc and step ~8 % slower")
  endif()
endif()

if(RDAR_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  find_package(benchmark REQUIRED)
endif()

# Where the real-city scenarios live when ../shared exists (tests skip when it does not).
set(RDAR_SHARED_DIR "${CMAKE_CURRENT_SOURCE_DIR}/../shared" CACHE PATH "Optional shared data folder")

add_subdirectory(idl)
add_subdirectory(common)
add_subdirectory(services)
if(RDAR_BUILD_TESTS)
  add_subdirectory(tests)
endif()
if(RDAR_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
