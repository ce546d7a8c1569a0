# dlsm_common: what every other part shares. No MPI, no ZeroMQ sockets (libzmq only for
# CURVE key pairs: curve_keys.cpp).
find_package(cppzmq REQUIRED) # Debian: cppzmq-dev (+ libzmq3-dev)
add_library(dlsm_common STATIC
  src/error.cpp
  src/untrusted_text.cpp
  src/model_config.cpp
  src/config_reader.cpp
  src/model_data.cpp
  src/region.cpp
  src/h5_util.cpp
  src/particles_h5.cpp
  src/result_files.cpp
  src/collector.cpp
  src/lattice.cpp
  src/hash.cpp
  src/checkpoint.cpp
  src/partition.cpp
  src/protocol.cpp
  src/protocol_names.cpp
  src/protocol_transfer.cpp
  src/protocol_job.cpp
  src/curve_keys.cpp
)
target_include_directories(dlsm_common PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(dlsm_common
  PUBLIC nlohmann_json::nlohmann_json
  PRIVATE hdf5::hdf5 OpenSSL::Crypto cppzmq)
target_compile_definitions(dlsm_common PRIVATE H5_USE_110_API)
