# dlsm_collector: the paper's Collector (its Figure 12) — merges a results folder's per-rank
# files into one HDF5 file with an XDMF sidecar for ParaView, writes the CSV histories and the
# gnuplot plots (collector.hpp).
add_library(dlsm_collector STATIC src/collector.cpp)
target_include_directories(dlsm_collector PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(dlsm_collector PUBLIC dlsm_results PRIVATE dlsm_h5)
