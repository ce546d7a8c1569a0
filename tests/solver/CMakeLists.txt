dlsm_add_unit_test(test_kinematics SOURCES test_kinematics.cpp LIBS dlsm_physics)
dlsm_add_unit_test(test_elastic SOURCES test_elastic.cpp LIBS dlsm_physics)
dlsm_add_unit_test(test_stability SOURCES test_stability.cpp LIBS dlsm_physics)
dlsm_add_unit_test(test_fracture SOURCES test_fracture.cpp LIBS dlsm_physics)
dlsm_add_unit_test(test_structured SOURCES test_structured.cpp LIBS dlsm_physics)
dlsm_add_unit_test(test_compact_storage SOURCES test_compact_storage.cpp LIBS dlsm_physics)
dlsm_add_unit_test(test_share_queue SOURCES test_share_queue.cpp LIBS dlsm_physics)

# The AVX2/AVX-512 kernels share no function by linkage with the rest (check_simd_symbols.sh).
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  add_test(NAME structured_simd_symbols
           COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/check_simd_symbols.sh $<TARGET_FILE:dlsm_physics>)
  set_tests_properties(structured_simd_symbols PROPERTIES LABELS unit)
endif()
