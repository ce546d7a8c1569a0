#pragma once
// The ghost layer: the paper's six-message scheme (its Figure 11; LAMMPS comm_brick). Ghosts
// are gathered in three sweeps, x then y then z; in each sweep a rank sends to its + and −
// neighbours every particle it holds (owned, or a ghost from an earlier sweep) whose reference
// position lies within `width` of that face, so corner and edge neighbours are reached through
// face neighbours. Subdomains thinner than `width` forward what they received in further rounds.
// Across a periodic boundary the copy is shifted by the period and its image recorded; with one
// rank along a periodic direction the neighbour is the rank itself.
//
// The plan (who sends which local entries to whom) is built once by build(); the field-named
// verbs apply it every step and write ghost entries only. All of them are collective: every rank
// must call them in the same order.

#include <cstdint>
#include <vector>

#include "dlsm/physics/comm.hpp"
#include "dlsm/physics/state.hpp"

namespace dlsm::physics {

// The box of reference positions a rank owns and its place in the process grid.
struct Subdomain {
    Vec3 lo{}, hi{};                    // m: owned region [lo, hi); ±inf at non-periodic ends
    std::array<int, 3> dims{1, 1, 1};   // process grid npx × npy × npz
    std::array<int, 3> coords{0, 0, 0}; // this rank's cell in the grid
    std::array<bool, 3> periodic{false, false, false};
    Vec3 period{}; // m: box extent along periodic directions
    Vec3 box_lo{}; // m: periodic box origin
};

// Rank of the grid cell `coords` (x fastest).
int grid_rank(const std::array<int, 3>& coords, const std::array<int, 3>& dims);

class Halo {
public:
    // Collective. Appends the ghost copies of every particle within `width` (m) of this rank's
    // subdomain (gid, x0, image, material, radius; the state arrays u, v, strain, W are the
    // caller's to size to p.size() afterwards) and records the plan. `width` must be below
    // half of every periodic period.
    void build(Particles& p, const Subdomain& sd, double width, Comm& comm);

    // Collective: ghost displacement u ← owner's (and ghost velocity when `with_velocity`).
    void forward_displacement(Particles& p, Comm& comm, bool with_velocity) const;
    // Collective: ghost strain ← owner's.
    void forward_strain(Particles& p, Comm& comm) const;
    // Collective: ghost W = τ A⁻¹ (energy shear form) ← owner's.
    void forward_shear_state(Particles& p, Comm& comm) const;

private:
    struct Swap {
        int dest = -1;                  // rank receiving `send`, or −1
        int src = -1;                   // rank we receive from, or −1
        std::vector<std::int32_t> send; // local indices packed, in order
        std::int32_t recv_first = 0;    // first ghost index written
        std::int32_t recv_count = 0;
        int tag = 0;
    };
    template <class T> void forward(std::vector<T>& field, Comm& comm) const;

    std::vector<Swap> swaps_;
    // Pack/unpack buffers reused by every forward (no allocation in the step loop once they
    // have grown to the largest message).
    mutable std::vector<std::byte> out_, in_;
};

} // namespace dlsm::physics
