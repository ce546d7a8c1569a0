# dlsm_results: what a run writes into its results folder — per-rank frame and geometry files
# and run.json (result_files.hpp), checkpoints for restarts (checkpoint.hpp). Formats and
# versions: docs/FORMATS.md.
add_library(dlsm_results STATIC
  src/result_files.cpp
  src/checkpoint.cpp
)
target_include_directories(dlsm_results PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(dlsm_results PUBLIC dlsm_model PRIVATE dlsm_h5)
