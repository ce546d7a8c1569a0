#include "dlsm/base/error.hpp"

namespace dlsm {

const char* to_string(ErrorCode code) {
    switch (code) {
    case ErrorCode::InvalidConfig:
        return "invalid_config";
    case ErrorCode::InvalidModel:
        return "invalid_model";
    case ErrorCode::InvalidResult:
        return "invalid_result";
    case ErrorCode::Io:
        return "io";
    case ErrorCode::Unstable:
        return "unstable";
    case ErrorCode::Internal:
        return "internal";
    }
    return "unknown";
}

} // namespace dlsm
