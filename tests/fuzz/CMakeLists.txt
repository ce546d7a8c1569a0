# libFuzzer targets of the parsers that take untrusted input (docs/FUZZING.md). Built only by
# the fuzz preset (DLSM_FUZZ=ON, clang++): every object has ASan + UBSan and fuzzer coverage
# (top-level CMakeLists.txt); the targets add libFuzzer's main. Run them with scripts/fuzz.sh.
#
# Each target fuzz_<name> has its seed corpus in corpus/<name>/ (committed, small) and may have
# a dictionary <name>.dict.
set(DLSM_FUZZ_TARGETS protocol header manifest config_json model_json particles_h5)
foreach(name IN LISTS DLSM_FUZZ_TARGETS)
  add_executable(fuzz_${name} fuzz_${name}.cpp)
  target_link_libraries(fuzz_${name} PRIVATE dlsm_model dlsm_protocol)
  target_include_directories(fuzz_${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  target_compile_definitions(fuzz_${name} PRIVATE
    DLSM_FUZZ_SEED_PARTICLES="${CMAKE_CURRENT_SOURCE_DIR}/corpus/particles_h5/bar.h5"
    DLSM_FUZZ_SEED_MODEL_JSON="${CMAKE_CURRENT_SOURCE_DIR}/corpus/model_json/bar.json")
endforeach()
# The strict JSON reader is private to dlsm_model (common/model/src/config_reader.hpp).
target_include_directories(fuzz_config_json PRIVATE ${PROJECT_SOURCE_DIR}/common/model/src)
target_link_libraries(fuzz_particles_h5 PRIVATE hdf5::hdf5)
add_custom_target(fuzz_all)
set(_all "")
foreach(name IN LISTS DLSM_FUZZ_TARGETS)
  list(APPEND _all fuzz_${name})
endforeach()
add_dependencies(fuzz_all ${_all})
