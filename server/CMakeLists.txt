# server/: dlsmd, the job daemon. dlsm_server holds everything but main (unit-tested in
# tests/server); dlsmd is a thin main with the hidden `shepherd` and `validate-model`
# subcommands the daemon runs itself with.
find_package(cppzmq REQUIRED) # Debian: cppzmq-dev (+ libzmq3-dev)

# The shepherd and the POSIX helpers: no shared library but libc, libstdc++ and nlohmann's header
# (dlsm-shepherd starts fast: it is exec'ed for every job). dlsm_base is static and the shepherd
# uses none of its hashing: --as-needed keeps the libcrypto that dlsm_base brings along off its
# NEEDED list (`ldd dlsm-shepherd`).
add_library(dlsm_shepherd_core STATIC src/posix_util.cpp src/shepherd.cpp)
target_include_directories(dlsm_shepherd_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(dlsm_shepherd_core PUBLIC dlsm_base nlohmann_json::nlohmann_json)
# launcher.hpp names protocol::JobSpec (header-only types): the headers, not the library.
target_include_directories(dlsm_shepherd_core PUBLIC
  $<TARGET_PROPERTY:dlsm_protocol,INTERFACE_INCLUDE_DIRECTORIES>)
add_executable(dlsm-shepherd app/shepherd_main.cpp)
target_link_libraries(dlsm-shepherd PRIVATE dlsm_shepherd_core)
target_link_options(dlsm-shepherd PRIVATE LINKER:--as-needed)

add_library(dlsm_server STATIC
  src/journal.cpp
  src/job_store.cpp
  src/transfer.cpp
  src/validator.cpp
  src/local_backend.cpp
  src/slurm_backend.cpp
  src/server.cpp
  src/server_requests.cpp
  src/server_jobs.cpp
  src/auth.cpp
  src/reply_ledger.cpp
)
target_include_directories(dlsm_server PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(dlsm_server
  PUBLIC dlsm_shepherd_core dlsm_protocol dlsm_results cppzmq spdlog::spdlog fmt::fmt Threads::Threads)
target_compile_definitions(dlsm_server PRIVATE DLSM_VERSION="${PROJECT_VERSION}")

add_executable(dlsmd app/dlsmd_main.cpp)
# dlsm_physics: `dlsmd validate-model` runs the solver's set-up checks (physics::preflight)
target_link_libraries(dlsmd PRIVATE dlsm_server dlsm_physics CLI11::CLI11)
add_dependencies(dlsmd dlsm-shepherd) # dlsmd runs the dlsm-shepherd next to it
target_compile_definitions(dlsmd PRIVATE DLSM_VERSION="${PROJECT_VERSION}")

# `cmake --install build --prefix ~/.local` puts dlsmd and dlsm-shepherd in ~/.local/bin (next to
# each other: dlsmd execs the shepherd beside it) and the systemd user unit in
# ~/.local/share/systemd/user (`systemctl --user enable --now dlsmd`).
install(TARGETS dlsmd dlsm-shepherd RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(FILES dlsmd.service DESTINATION ${CMAKE_INSTALL_DATAROOTDIR}/systemd/user)
