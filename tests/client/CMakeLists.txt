dlsm_add_unit_test(test_builders SOURCES test_builders.cpp LIBS dlsm_client)
target_compile_definitions(test_builders PRIVATE DLSM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
dlsm_add_unit_test(test_job_options SOURCES test_job_options.cpp LIBS dlsm_client LABELS client)
