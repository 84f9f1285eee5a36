# Simulator core (no DDS): geometry, ego model, episode core, fake and SUMO simulators, scenarios.
rdar_library(rdar_sim_core
  SOURCES geometry.cc ego_model.cc driving_rules.cc sim_options.cc episode_core.cc fake_simulator.cc abort_context.cc stale_back_lanes.cc
  DEPS rdar_scene rdar_core)
rdar_test(sim_core_test SOURCES geometry_test.cc core_test.cc fake_simulator_test.cc abort_context_test.cc stale_back_lanes_test.cc
          DEPS rdar_sim_core)

if(RDAR_WITH_SUMO)
  rdar_library(rdar_sim_sumo
    SOURCES sumo_simulator.cc sumo_leaks.cc sumo_options.cc sumo_home.cc state_store.cc warm_start.cc command_runner.cc extra_demand.cc
            sumo_road_geometry.cc scenario_files.cc city_demand.cc scenario_gen.cc
    DEPS rdar_sim_core SUMO::libsumocpp)
  # sumo_leaks.h: every executable linking the SUMO simulator exports our replacements of
  # libsumocpp.so's leaking functions, so that the library's calls reach them.
  target_link_options(rdar_sim_sumo INTERFACE
    "LINKER:--export-dynamic-symbol=_ZN11StringUtils16transcodeToLocalERKNSt7__cxx1112basic_stringIcSt11char_traitsIcESaIcEEE"
    "LINKER:--export-dynamic-symbol=_ZN11StringUtils18transcodeFromLocalERKNSt7__cxx1112basic_stringIcSt11char_traitsIcESaIcEEE"
    "LINKER:--export-dynamic-symbol=_ZN11OptionsCont14addCallExampleERKNSt7__cxx1112basic_stringIcSt11char_traitsIcESaIcEEES7_")
  rdar_test(sim_sumo_test SOURCES sumo_simulator_test.cc DEPS rdar_sim_sumo TIMEOUT 1500)
  # The warm-start cache and the extra-demand generation through their seams (fakes, no SUMO run).
  rdar_test(sim_seams_test SOURCES warm_start_test.cc extra_demand_test.cc DEPS rdar_sim_sumo)
endif()
