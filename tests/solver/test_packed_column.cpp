// PackedColumn (solver/physics/include/dlsm/physics/packed_column.hpp): every form returns
// exactly the values appended, and the column takes the narrowest form that holds them.
#include <cstdint>
#include <vector>

#include <catch2/catch.hpp>

#include "dlsm/physics/packed_column.hpp"

using dlsm::physics::PackedColumn;

namespace {

template <class T>
void check_holds(const PackedColumn<T>& c, const std::vector<T>& values) {
    REQUIRE(c.size() == values.size());
    for (std::size_t k = 0; k < values.size(); ++k) {
        INFO("entry " << k);
        CHECK(c[k] == values[k]);
    }
}

template <class T>
PackedColumn<T> column_of(const std::vector<T>& values) {
    PackedColumn<T> c;
    c.reserve(values.size());
    for (T v : values) c.push_back(v);
    return c;
}

} // namespace

TEST_CASE("a packed column stores one value for all, 16 bits, or 32, and returns what was appended",
          "[physics][packed_column]") {
    using Form = PackedColumn<std::int32_t>::Form;
    SECTION("one material everywhere: no bytes per entry") {
        const std::vector<std::uint32_t> v(1000, 3u);
        const auto c = column_of(v);
        CHECK(c.form() == PackedColumn<std::uint32_t>::Form::Uniform);
        CHECK(c.bytes_per_entry() == 0);
        check_holds(c, v);
    }
    SECTION("differences within 16 bits, the extremes included") {
        const std::vector<std::int32_t> v{-10101, -10101, -1, 0, 32767, -32768, 7};
        const auto c = column_of(v);
        CHECK(c.form() == Form::Narrow);
        CHECK(c.bytes_per_entry() == 2);
        check_holds(c, v);
    }
    SECTION("a value past 16 bits widens the column, in each earlier form") {
        for (const std::vector<std::int32_t>& v :
             {std::vector<std::int32_t>{5, 5, 5, 40401}, std::vector<std::int32_t>{5, -6, 7, -32769, 3},
              std::vector<std::int32_t>{70000}, std::vector<std::int32_t>{70000, 70000, 1}}) {
            const auto c = column_of(v);
            INFO("first " << v.front() << ", last " << v.back());
            CHECK(c.form() == (v.size() == 1 ? Form::Uniform : Form::Wide));
            check_holds(c, v);
        }
    }
    SECTION("unsigned: 65535 is narrow, 65536 is not") {
        const auto narrow = column_of(std::vector<std::uint32_t>{0, 65535});
        CHECK(narrow.form() == PackedColumn<std::uint32_t>::Form::Narrow);
        check_holds(narrow, {0, 65535});
        const auto wide = column_of(std::vector<std::uint32_t>{65535, 65536});
        CHECK(wide.form() == PackedColumn<std::uint32_t>::Form::Wide);
        check_holds(wide, {65535, 65536});
    }
    SECTION("append_to, take_wide and clear") {
        const std::vector<std::uint32_t> v{9, 1, 400, 2};
        auto c = column_of(v);
        std::vector<std::uint16_t> part;
        c.append_to(part, 1, 3);
        CHECK(part == std::vector<std::uint16_t>{1, 400});
        CHECK(c.take_wide() == v);
        CHECK(c.empty());
        CHECK(c.form() == PackedColumn<std::uint32_t>::Form::Uniform);
        c.push_back(4);
        check_holds(c, {4});
    }
}
