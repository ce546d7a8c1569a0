#pragma once
// A per-bond-copy integer column (the model's bond columns while the solver sets up) held in the
// narrowest of three forms that stores every value exactly:
//   uniform  one value for every entry (a block of one bond material): no bytes per entry;
//   narrow   16 bits per entry (the few hundred direction entries of a lattice; the partner
//            differences of a lattice up to ~180 particles per layer side);
//   wide     T (32 bits).
// Appending a value the current form cannot hold converts the column to the next form once
// (O(size) then). Reading is a branch on the form: for set-up loops, not the step.

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <type_traits>
#include <vector>

namespace dlsm::physics {

template <class T> class PackedColumn {
    static_assert(std::is_same_v<T, std::int32_t> || std::is_same_v<T, std::uint32_t>);

public:
    using Narrow = std::conditional_t<std::is_signed_v<T>, std::int16_t, std::uint16_t>;
    enum class Form { Uniform, Narrow, Wide };

    std::size_t size() const { return size_; }
    bool empty() const { return size_ == 0; }
    Form form() const { return form_; }
    // Bytes held per entry (0, 2 or sizeof(T)): what the column costs.
    std::size_t bytes_per_entry() const {
        return form_ == Form::Uniform ? 0 : form_ == Form::Narrow ? sizeof(Narrow) : sizeof(T);
    }

    T operator[](std::size_t k) const {
        switch (form_) {
        case Form::Uniform:
            return uniform_;
        case Form::Narrow:
            return T(narrow_[k]);
        case Form::Wide:
            break;
        }
        return wide_[k];
    }

    // Capacity for n entries in whichever array the column grows into (a hint, no bytes now).
    void reserve(std::size_t n) { hint_ = n; }

    void push_back(T v) {
        if (form_ == Form::Uniform) {
            if (size_ == 0 || v == uniform_) {
                uniform_ = v;
                ++size_;
                return;
            }
            if (fits_narrow(v) && fits_narrow(uniform_)) {
                narrow_.reserve(std::max(hint_, size_ + 1));
                narrow_.assign(size_, Narrow(uniform_));
                form_ = Form::Narrow;
            } else {
                wide_.reserve(std::max(hint_, size_ + 1));
                wide_.assign(size_, uniform_);
                form_ = Form::Wide;
            }
        } else if (form_ == Form::Narrow && !fits_narrow(v)) {
            wide_.reserve(std::max(hint_, size_ + 1));
            wide_.assign(narrow_.begin(), narrow_.end());
            std::vector<Narrow>().swap(narrow_);
            form_ = Form::Wide;
        }
        if (form_ == Form::Narrow) {
            narrow_.push_back(Narrow(v));
        } else {
            wide_.push_back(v);
        }
        ++size_;
    }

    // Entries [first, last) appended to `out` as U (every value must fit U: the caller's check).
    template <class U>
    void append_to(std::vector<U>& out, std::size_t first, std::size_t last) const {
        for (std::size_t k = first; k < last; ++k)
            out.push_back(U((*this)[k]));
    }

    // The values at full width; the column is left empty (its memory released first where it
    // can be: a wide column's array is moved out).
    std::vector<T> take_wide() {
        std::vector<T> out;
        if (form_ == Form::Wide) {
            out = std::move(wide_);
        } else {
            out.reserve(size_);
            for (std::size_t k = 0; k < size_; ++k)
                out.push_back((*this)[k]);
        }
        clear();
        return out;
    }

    // Empty, memory released.
    void clear() {
        std::vector<Narrow>().swap(narrow_);
        std::vector<T>().swap(wide_);
        size_ = 0;
        uniform_ = T{};
        form_ = Form::Uniform;
    }

private:
    static bool fits_narrow(T v) {
        return v >= T(std::numeric_limits<Narrow>::min()) &&
               v <= T(std::numeric_limits<Narrow>::max());
    }

    std::size_t size_ = 0;
    std::size_t hint_ = 0;
    Form form_ = Form::Uniform;
    T uniform_{};
    std::vector<Narrow> narrow_;
    std::vector<T> wide_;
};

} // namespace dlsm::physics
