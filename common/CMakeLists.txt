# common/: what the solver, the daemon and the client share, as six libraries that depend
# downwards only (each folder's CMakeLists.txt says what it holds):
#
#   dlsm_base       errors, SHA-256, atomic files, processes, paths, hex, time, quoting, exit codes
#   dlsm_h5         the hardened HDF5 reader/writer every format goes through      (base)
#   dlsm_model      model.json, particles.h5, lattices, regions, partitions         (h5, base)
#   dlsm_results    per-rank frames and geometry, run.json, checkpoints             (model)
#   dlsm_collector  merge into one HDF5 + XDMF, CSV histories, plots               (results)
#   dlsm_protocol   the wire protocol: messages, names, transfer, job states, keys  (base)
#
# No MPI and no ZeroMQ sockets anywhere here (libzmq only for CURVE key pairs).
add_subdirectory(base)
add_subdirectory(h5)
add_subdirectory(model)
add_subdirectory(results)
add_subdirectory(collector)
add_subdirectory(protocol)
