# Multi-process and integration tests, and benchmarks under bench/.
foreach(sub integration interop slurm bench rogue)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${sub}/CMakeLists.txt)
    add_subdirectory(${sub})
  endif()
endforeach()

# The libFuzzer harnesses (tests/fuzz), short: deploy/fuzz.sh builds only their libraries with
# clang-14 + ASan/UBSan in their own tree and runs each for a few seconds over the seed and
# regression corpus; any crash fails. Skipped (not registered) without clang++-14.
find_program(RDAR_CLANGXX14 clang++-14)
set(RDAR_FUZZ_BUILD_DIR "${PROJECT_BINARY_DIR}/fuzz-tree" CACHE PATH "Build tree of fuzz_short (an existing deploy/fuzz.sh tree is reused)")
if(RDAR_CLANGXX14)
  add_test(NAME fuzz_short COMMAND ${PROJECT_SOURCE_DIR}/deploy/fuzz.sh --build-dir ${RDAR_FUZZ_BUILD_DIR} 3)
  set_tests_properties(fuzz_short PROPERTIES TIMEOUT 1200 ENVIRONMENT "JOBS=2")
endif()
