#pragma once
// error_of(f, code): runs f, checks that it throws a dlsm::Error with `code`, and returns the
// message (for CHECK_THAT(..., Contains("the field"))). A call that throws nothing fails the test.
#include <catch2/catch.hpp>

#include <string>

#include "dlsm/base/error.hpp"

template <class F> std::string error_of(F&& f, dlsm::ErrorCode code) {
    try {
        f();
    } catch (const dlsm::Error& e) {
        CHECK(e.code() == code);
        return e.what();
    }
    FAIL("no dlsm::Error thrown");
    return {};
}
