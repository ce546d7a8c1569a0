#include "dlsm/physics/halo.hpp"

#include <cmath>
#include <cstring>
#include <limits>

#include "dlsm/base/error.hpp"

namespace dlsm::physics {

namespace {

// Static data of a new ghost, sent once when the plan is built.
struct GhostInit {
    std::int64_t gid;
    Vec3 x0;
    double radius;
    std::int32_t material;
    Image image;
    std::int8_t pad;
};

template <class T> void append_bytes(std::vector<std::byte>& buf, const T& value) {
    const auto at = buf.size();
    buf.resize(at + sizeof(T));
    std::memcpy(buf.data() + at, &value, sizeof(T));
}

void resize_ghost_arrays(Particles& p, std::size_t n) {
    p.gid.resize(n);
    p.x0.resize(n);
    p.image.resize(n, Image{0, 0, 0}); // (each entry then set)
    p.material.resize(n, p.material.size() > 0 ? p.material[0] : 0);
    p.radius.resize(n, p.radius.size() > 0 ? p.radius[0] : 0.0); // (each entry then set)
}

} // namespace

int grid_rank(const std::array<int, 3>& c, const std::array<int, 3>& dims) {
    return c[0] + dims[0] * (c[1] + dims[1] * c[2]);
}

void Halo::build(Particles& p, const Subdomain& sd, double width, Comm& comm) {
    swaps_.clear();
    int tag = 100;
    for (int d = 0; d < 3; ++d) {
        if (sd.periodic[d] && !(width < 0.5 * sd.period[d])) {
            throw Error(ErrorCode::InvalidModel,
                        "the ghost layer (" + std::to_string(width) +
                            " m: longest bond or contact reach) must be shorter than half the "
                            "period along " +
                            std::string(1, char('x' + d)) + " (" + std::to_string(sd.period[d]) +
                            " m)");
        }
        if (sd.dims[d] == 1 && !sd.periodic[d])
            continue;

        const auto c = sd.coords;
        const bool last = c[d] + 1 == sd.dims[d];
        const bool first = c[d] == 0;
        auto neighbour = [&](int offset) {
            auto n = c;
            n[d] += offset;
            if (n[d] < 0 || n[d] >= sd.dims[d]) {
                if (!sd.periodic[d])
                    return -1;
                n[d] = (n[d] + sd.dims[d]) % sd.dims[d];
            }
            return grid_rank(n, sd.dims);
        };
        const int plus = neighbour(+1);
        const int minus = neighbour(-1);

        // Rounds needed so that every rank receives everything within `width` of its faces even
        // when some subdomains are thinner than `width` (same on all ranks).
        const double my_width = sd.hi[d] - sd.lo[d];
        const double min_width =
            comm.min_of(std::isfinite(my_width) ? my_width : std::numeric_limits<double>::max());
        const int rounds = std::max(1, int(std::ceil(width / min_width - 1e-12)));

        const auto before_dim = static_cast<std::int32_t>(p.size());
        for (int side : {+1, -1}) {
            const int dest = side > 0 ? plus : minus;
            const int src = side > 0 ? minus : plus;
            const bool wrap = side > 0 ? last : first;
            std::int32_t cand_begin = 0, cand_end = before_dim;
            for (int r = 0; r < rounds; ++r) {
                Swap s;
                s.dest = dest;
                s.src = src;
                s.tag = tag++;
                for (std::int32_t i = cand_begin; i < cand_end; ++i) {
                    const double x = p.x0[i][d];
                    const bool near = side > 0 ? x >= sd.hi[d] - width : x < sd.lo[d] + width;
                    if (near && dest >= 0)
                        s.send.push_back(i);
                }
                std::vector<std::byte> out;
                out.reserve(s.send.size() * sizeof(GhostInit));
                for (std::int32_t i : s.send) {
                    GhostInit g{p.gid[i], p.x0[i], p.radius[i], p.material[i], p.image[i], 0};
                    if (wrap) {
                        g.x0[d] -= side * sd.period[d];
                        g.image[d] = static_cast<std::int8_t>(g.image[d] - side);
                    }
                    append_bytes(out, g);
                }
                // Counts first, then the records.
                std::vector<std::byte> count_out, count_in(src >= 0 ? sizeof(std::int64_t) : 0);
                append_bytes(count_out, static_cast<std::int64_t>(s.send.size()));
                comm.exchange(dest, count_out, src, count_in, s.tag);
                std::int64_t n_in = 0;
                if (src >= 0)
                    std::memcpy(&n_in, count_in.data(), sizeof(n_in));
                std::vector<std::byte> in(static_cast<std::size_t>(n_in) * sizeof(GhostInit));
                comm.exchange(dest, out, src, in, s.tag);

                s.recv_first = static_cast<std::int32_t>(p.size());
                s.recv_count = static_cast<std::int32_t>(n_in);
                resize_ghost_arrays(p, p.size() + static_cast<std::size_t>(n_in));
                for (std::int64_t k = 0; k < n_in; ++k) {
                    GhostInit g;
                    std::memcpy(&g, in.data() + k * sizeof(GhostInit), sizeof(GhostInit));
                    const auto at = static_cast<std::size_t>(s.recv_first + k);
                    p.gid[at] = g.gid;
                    p.x0[at] = g.x0;
                    p.image.set(at, g.image);
                    p.material.set(at, g.material);
                    p.radius.set(at, g.radius);
                }
                cand_begin = s.recv_first;
                cand_end = s.recv_first + s.recv_count;
                swaps_.push_back(std::move(s));
            }
        }
    }
}

template <class T> void Halo::forward(std::vector<T>& field, Comm& comm) const {
    std::vector<std::byte>& out = out_;
    std::vector<std::byte>& in = in_;
    for (const Swap& s : swaps_) {
        out.resize(s.send.size() * sizeof(T));
        for (std::size_t k = 0; k < s.send.size(); ++k) {
            std::memcpy(out.data() + k * sizeof(T), &field[s.send[k]], sizeof(T));
        }
        in.resize(static_cast<std::size_t>(s.recv_count) * sizeof(T));
        comm.exchange(s.dest, out, s.src, in, s.tag);
        if (s.recv_count > 0) {
            std::memcpy(&field[s.recv_first], in.data(), in.size());
        }
    }
}

void Halo::forward_displacement(Particles& p, Comm& comm, bool with_velocity) const {
    forward(p.u, comm);
    if (with_velocity)
        forward(p.v, comm);
}

void Halo::forward_strain(Particles& p, Comm& comm) const {
    forward(p.strain, comm);
}

void Halo::forward_shear_state(Particles& p, Comm& comm) const {
    // W as its symmetric part S (6 values, component-major columns) and its skew part K (3:
    // the owner's slot, or zeros), packed entry by entry; every ghost has a K slot.
    constexpr std::size_t kEntry = 9 * sizeof(double);
    std::vector<std::byte>& out = out_;
    std::vector<std::byte>& in = in_;
    ShearWField& w = p.shear_w;
    for (const Swap& s : swaps_) {
        out.resize(s.send.size() * kEntry);
        for (std::size_t k = 0; k < s.send.size(); ++k) {
            const std::size_t i = std::size_t(s.send[k]);
            double e[9];
            const Sym6 sym = w.sym_of(i);
            const Vec3 skew = w.skew_value(i);
            for (std::size_t c = 0; c < 6; ++c)
                e[c] = sym[c];
            for (std::size_t c = 0; c < 3; ++c)
                e[6 + c] = skew[c];
            std::memcpy(out.data() + k * kEntry, e, kEntry);
        }
        in.resize(static_cast<std::size_t>(s.recv_count) * kEntry);
        comm.exchange(s.dest, out, s.src, in, s.tag);
        for (std::int32_t k = 0; k < s.recv_count; ++k) {
            double e[9];
            std::memcpy(e, in.data() + std::size_t(k) * kEntry, kEntry);
            w.set(std::size_t(s.recv_first) + std::size_t(k),
                  Sym6{e[0], e[1], e[2], e[3], e[4], e[5]}, Vec3{e[6], e[7], e[8]});
        }
    }
}

} // namespace dlsm::physics
