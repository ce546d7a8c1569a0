cmake_minimum_required(VERSION 3.25)
project(dlsm VERSION 0.1.0 LANGUAGES C CXX
        DESCRIPTION "Distinct Lattice Spring Model: parallel solver, job daemon and client")

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

option(DLSM_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(DLSM_BUILD_TESTS "Build the test suite" ON)
option(DLSM_NATIVE "Optimise for this machine's CPU (benchmarks only; results stay deterministic per binary)" OFF)
# The libFuzzer build (tests/fuzz, docs/FUZZING.md, preset "fuzz"): clang++ only, the libraries of common/
# and the fuzz targets alone, every object built with ASan + UBSan and fuzzer coverage.
option(DLSM_FUZZ "Build only the libraries of common/ and the libFuzzer targets of tests/fuzz (clang++)" OFF)

# Warnings everywhere; floating-point contraction off so that a kernel gives the same bits
# whatever the compiler decides to fuse (the determinism contract of docs/ARCHITECTURE.md).
add_compile_options(-Wall -Wextra -Wpedantic -ffp-contract=off)
# GCC 12 at -O3 warns -Wrestrict inside std::string appends (a false positive, GCC bug 105329).
if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
  add_compile_options(-Wno-restrict)
endif()
if(DLSM_NATIVE)
  add_compile_options(-march=native)
endif()
if(DLSM_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)

if(DLSM_FUZZ)
  # The parsers under fuzz live in common/; the solver, daemon and client (MPI, OpenMP, the
  # main g++ build) are not part of this build.
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "DLSM_FUZZ needs clang++ (libFuzzer): cmake --preset fuzz")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer
                      -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
  find_package(HDF5 REQUIRED COMPONENTS C)
  find_package(nlohmann_json 3.10 REQUIRED)
  find_package(OpenSSL REQUIRED COMPONENTS Crypto)
  add_subdirectory(common)
  add_subdirectory(tests/fuzz)
  return()
endif()

find_package(OpenMP REQUIRED COMPONENTS CXX)
find_package(MPI REQUIRED COMPONENTS CXX)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(nlohmann_json 3.10 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(spdlog REQUIRED)
find_package(fmt REQUIRED)
find_package(OpenSSL REQUIRED COMPONENTS Crypto)
find_package(Threads REQUIRED)

include(GNUInstallDirs) # install() destinations: bin/, share/systemd/user
add_subdirectory(common)
add_subdirectory(solver)
add_subdirectory(server)
add_subdirectory(client)

if(DLSM_BUILD_TESTS)
  enable_testing()
  find_package(Catch2 2 REQUIRED)
  include(DlsmTesting)
  add_subdirectory(tests)
endif()
# Benchmarks built by name only (bench/README.md); after tests/, whose Slurm fixture one uses.
add_subdirectory(bench/slurm)
