# client/: `dlsm`, the workstation command line. dlsm_client holds everything but main (the
# command groups and the model builders, unit-tested in tests/client); dlsm is a thin main.
find_package(PNG REQUIRED) # Debian: libpng-dev (the image-based builder reads PNG)
find_package(cppzmq REQUIRED) # Debian: cppzmq-dev (the job commands talk to dlsmd)
find_package(libssh REQUIRED CONFIG) # Debian: libssh-dev (ssh:// servers; imported target `ssh`)

add_library(dlsm_client STATIC
  src/cli_support.cpp
  src/model_commands.cpp
  src/validate_command.cpp
  src/merge_command.cpp
  src/job_connection.cpp
  src/job_process.cpp
  src/job_progress.cpp
  src/job_util.cpp
  src/job_scheduler.cpp
  src/job_commands.cpp
  src/job_watch.cpp
  src/job_fetch.cpp
  src/job_run.cpp
  src/job_server.cpp
  src/job_connect.cpp
  src/job_keys.cpp
  src/ssh_session.cpp
  src/ssh_tunnel.cpp
  src/builders/common.cpp
  src/builders/box.cpp
  src/builders/brazilian_disc.cpp
  src/builders/tbm_cutter.cpp
  src/builders/uniaxial_image.cpp
  src/builders/grey_image.cpp
  src/builders/blast_tunnel.cpp
)
target_include_directories(dlsm_client PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src)
target_link_libraries(dlsm_client
  PUBLIC dlsm_collector dlsm_protocol CLI11::CLI11 fmt::fmt spdlog::spdlog
  # dlsm_physics: `dlsm validate` runs the solver's set-up checks (physics::preflight)
  PRIVATE dlsm_physics PNG::PNG cppzmq ssh)
target_compile_definitions(dlsm_client PRIVATE DLSM_VERSION="${PROJECT_VERSION}")

add_executable(dlsm app/main.cpp)
target_link_libraries(dlsm PRIVATE dlsm_client)
install(TARGETS dlsm RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
