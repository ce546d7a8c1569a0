# dlsm_protocol: the wire protocol between client and daemon (docs/PROTOCOL.md) — the message
# grammar, error codes, limits and the bounded header reader (protocol.hpp), names from the
# network (protocol_names.hpp), manifests and the chunk window (protocol_transfer.hpp), job
# states and the job spec (protocol_job.hpp), CURVE key files (curve_keys.hpp), and where
# client and daemon meet (endpoint.hpp: the state folder, loopback endpoints). No sockets:
# they live in the daemon and the client.
find_package(cppzmq REQUIRED) # Debian: cppzmq-dev (+ libzmq3-dev)
add_library(dlsm_protocol STATIC
  src/protocol.cpp
  src/protocol_names.cpp
  src/protocol_transfer.cpp
  src/protocol_job.cpp
  src/curve_keys.cpp
  src/endpoint.cpp
)
target_include_directories(dlsm_protocol PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(dlsm_protocol PUBLIC dlsm_base nlohmann_json::nlohmann_json PRIVATE cppzmq)
