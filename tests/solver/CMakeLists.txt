dlsm_add_unit_test(test_kinematics SOURCES test_kinematics.cpp LIBS dlsm_physics)
dlsm_add_unit_test(test_elastic SOURCES test_elastic.cpp LIBS dlsm_physics)
dlsm_add_unit_test(test_stability SOURCES test_stability.cpp LIBS dlsm_physics)
dlsm_add_unit_test(test_fracture SOURCES test_fracture.cpp LIBS dlsm_physics)
