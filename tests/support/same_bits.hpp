#pragma once
// Bit-for-bit equality of two arrays of trivially copyable values (doubles compared by their
// bits: −0 differs from +0 and a NaN equals itself), the comparison the determinism tests need.
#include <cstring>
#include <vector>

template <class T> bool same_bits(const std::vector<T>& a, const std::vector<T>& b) {
    return a.size() == b.size() &&
           (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(T)) == 0);
}
