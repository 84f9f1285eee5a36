# Multi-process and integration tests, and benchmarks under bench/.
foreach(sub integration interop slurm bench rogue)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${sub}/CMakeLists.txt)
    add_subdirectory(${sub})
  endif()
endforeach()
