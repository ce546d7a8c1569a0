
dlsm_add_unit_test(test_lattice SOURCES test_lattice.cpp LIBS dlsm_common)
dlsm_add_unit_test(test_particles_h5 SOURCES test_particles_h5.cpp LIBS dlsm_common hdf5::hdf5)
dlsm_add_unit_test(test_result_files SOURCES test_result_files.cpp LIBS dlsm_common hdf5::hdf5)
dlsm_add_unit_test(test_validate_model SOURCES test_validate_model.cpp LIBS dlsm_common)
dlsm_add_unit_test(test_model_config SOURCES test_model_config.cpp LIBS dlsm_common)
