#include "dlsm/physics/comm.hpp"

#include "dlsm/base/error.hpp"

namespace dlsm::physics {

void SelfComm::exchange(int dest, const std::vector<std::byte>& send, int src,
                        std::vector<std::byte>& recv, int /*tag*/) {
    if (dest < 0 && src < 0)
        return;
    if (dest != 0 || src != 0 || recv.size() != send.size()) {
        throw Error(ErrorCode::Internal, "SelfComm: exchange with another rank or size mismatch");
    }
    recv = send;
}

} // namespace dlsm::physics
