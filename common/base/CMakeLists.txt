# dlsm_base: the helpers every other part uses and that know nothing of models, results or
# the wire — typed errors (error.hpp), SHA-256 (hash.hpp), owned descriptors (fd.hpp), files
# that appear whole or not at all (atomic_file.hpp), child processes (process.hpp), finding
# programs (paths.hpp), hex and random ids (hex.hpp), UTC time stamps (time.hpp), quoting of
# untrusted text in messages (untrusted_text.hpp), and the solver's exit statuses
# (solver_exit.hpp). Depends on nothing of ours; only hash.cpp needs a library (libcrypto),
# so a program that does not hash links none (dlsm-shepherd: -Wl,--as-needed).
add_library(dlsm_base STATIC
  src/error.cpp
  src/hash.cpp
  src/fd.cpp
  src/atomic_file.cpp
  src/process.cpp
  src/paths.cpp
  src/hex.cpp
  src/time.cpp
  src/untrusted_text.cpp
)
target_include_directories(dlsm_base PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(dlsm_base PRIVATE OpenSSL::Crypto)
