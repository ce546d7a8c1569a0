# dlsm_model: what a DLSM model is — model.json (model_config.hpp: parsed and validated with
# the JSON path, value and range in every error; the strict reader in src/config_reader.hpp is
# private), particles.h5 and its bounds (model_data.hpp), regions, the lattice generators
# (lattice.hpp) and the cut into ranks (partition.hpp).
add_library(dlsm_model STATIC
  src/model_config.cpp
  src/config_reader.cpp
  src/model_data.cpp
  src/region.cpp
  src/particles_h5.cpp
  src/lattice.cpp
  src/partition.cpp
)
target_include_directories(dlsm_model PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(dlsm_model PUBLIC dlsm_base nlohmann_json::nlohmann_json PRIVATE dlsm_h5)
