
# dlsm_base's shared helpers (processes, paths, hex, time, atomic files, quoting) and
# dlsm_protocol's endpoint.hpp.
dlsm_add_unit_test(test_base SOURCES test_base.cpp LIBS dlsm_protocol)
dlsm_add_unit_test(test_lattice SOURCES test_lattice.cpp LIBS dlsm_collector dlsm_protocol)
dlsm_add_unit_test(test_particles_h5 SOURCES test_particles_h5.cpp LIBS dlsm_collector dlsm_protocol hdf5::hdf5)
dlsm_add_unit_test(test_result_files SOURCES test_result_files.cpp LIBS dlsm_collector dlsm_protocol hdf5::hdf5)
dlsm_add_unit_test(test_bond_columns SOURCES test_bond_columns.cpp LIBS dlsm_collector dlsm_protocol)
dlsm_add_unit_test(test_validate_model SOURCES test_validate_model.cpp LIBS dlsm_collector dlsm_protocol)
dlsm_add_unit_test(test_model_config SOURCES test_model_config.cpp LIBS dlsm_collector dlsm_protocol)
dlsm_add_unit_test(test_curve_keys SOURCES test_curve_keys.cpp LIBS dlsm_collector dlsm_protocol)

# The Collector (common/collector/src/collector.cpp).
dlsm_add_unit_test(test_collector SOURCES test_collector.cpp LIBS dlsm_collector dlsm_protocol hdf5::hdf5)
# ParaView reads the merged XDMF: make_sample_results writes and merges a synthetic results
# folder (the fixture), then check_xdmf.py asserts points, arrays and time steps with each of
# ParaView's XDMF readers. Needs Debian's paraview + python3-paraview; without pvpython the
# test fails saying so (never skipped).
add_executable(make_sample_results make_sample_results.cpp)
target_link_libraries(make_sample_results PRIVATE dlsm_collector)
set(DLSM_SAMPLE_RESULTS ${CMAKE_CURRENT_BINARY_DIR}/sample_results)
add_test(NAME make_sample_results COMMAND make_sample_results ${DLSM_SAMPLE_RESULTS})
set_tests_properties(make_sample_results PROPERTIES
                     FIXTURES_SETUP dlsm_sample_results LABELS "unit;collector")
find_program(DLSM_PVPYTHON pvpython)
if(DLSM_PVPYTHON)
  add_test(NAME check_xdmf_paraview
           COMMAND ${DLSM_PVPYTHON} --force-offscreen-rendering
                   ${CMAKE_CURRENT_SOURCE_DIR}/check_xdmf.py
                   ${DLSM_SAMPLE_RESULTS}/merged/results.xdmf 72
                   displacement,velocity,strain,damage,broken_bonds,material,id 0,0.25,0.5)
else()
  file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/pvpython_missing.cmake
       "message(FATAL_ERROR \"check_xdmf_paraview: pvpython not found: install ParaView "
       "(Debian: apt-get install -y paraview python3-paraview), then re-run cmake\")\n")
  add_test(NAME check_xdmf_paraview
           COMMAND ${CMAKE_COMMAND} -P ${CMAKE_CURRENT_BINARY_DIR}/pvpython_missing.cmake)
endif()
set_tests_properties(check_xdmf_paraview PROPERTIES
                     FIXTURES_REQUIRED dlsm_sample_results LABELS "paraview;collector"
                     TIMEOUT 300)
