# dlsm_h5: the one way this project reads and writes HDF5 (h5_util.hpp). Every read is
# bounded and hardened against hostile files (no external links, external storage, virtual
# datasets, plugins or unknown filters; element sizes and extents checked before allocating);
# every write is atomic. The formats in dlsm_model and dlsm_results are built on it.
add_library(dlsm_h5 STATIC src/h5_util.cpp)
target_include_directories(dlsm_h5 PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(dlsm_h5 PUBLIC dlsm_base hdf5::hdf5)
target_compile_definitions(dlsm_h5 PUBLIC H5_USE_110_API)
