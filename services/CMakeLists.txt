# One folder per service process; each adds itself when it exists.
foreach(svc common param_server sim_worker actor learner evaluator monitor tools)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${svc}/CMakeLists.txt)
    add_subdirectory(${svc})
  endif()
endforeach()
