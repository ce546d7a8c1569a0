#include "dlsm/physics/simulation.hpp"

#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <sstream>
#include <unordered_map>

#ifdef __GLIBC__
#include <malloc.h>
#endif

#ifdef _OPENMP
#include <omp.h>
#endif

#include "dlsm/base/error.hpp"
#include "dlsm/physics/micro_params.hpp"
#include "dlsm/physics/reduce.hpp"

namespace dlsm::physics {

namespace {

using Clock = std::chrono::steady_clock;

struct ScopedTimer {
    double& acc;
    Clock::time_point t0 = Clock::now();
    explicit ScopedTimer(double& a) : acc(a) {}
    ~ScopedTimer() { acc += std::chrono::duration<double>(Clock::now() - t0).count(); }
};

std::uint64_t splitmix64(std::uint64_t x) {
    x += 0x9E3779B97F4A7C15ull;
    x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
    x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
    return x ^ (x >> 31);
}

double unit_hash(std::int64_t gid, int k) {
    const auto h = splitmix64(static_cast<std::uint64_t>(gid) * 3u + static_cast<std::uint64_t>(k));
    return double(h >> 11) * 0x1.0p-53 * 2.0 - 1.0; // [-1, 1)
}

double interpolate(const TimeHistory& h, double t) {
    if (h.t.empty())
        return 0.0;
    if (t <= h.t.front())
        return h.value.front();
    if (t >= h.t.back())
        return h.value.back();
    const auto it = std::upper_bound(h.t.begin(), h.t.end(), t);
    const auto k = static_cast<std::size_t>(it - h.t.begin());
    const double t0 = h.t[k - 1], t1 = h.t[k];
    const double w = (t - t0) / (t1 - t0);
    return h.value[k - 1] + w * (h.value[k] - h.value[k - 1]);
}

// The local entries (owned and ghosts) by global id: a particle's ghosts at other periodic
// images share its gid, so the caller's test tells them apart (the reference position for a
// bond partner, the image for a contact partner).
class EntriesByGid {
public:
    explicit EntriesByGid(const std::vector<std::int64_t>& gid) : where_(gid.size()) {
        for (std::size_t i = 0; i < gid.size(); ++i)
            where_[i] = {gid[i], std::int32_t(i)};
        std::sort(where_.begin(), where_.end());
    }
    // The first entry (in local order) with this gid that `match(local index)` accepts, or −1.
    template <class Match> std::int32_t find(std::int64_t gid, const Match& match) const {
        auto it = std::lower_bound(
            where_.begin(), where_.end(),
            std::pair<std::int64_t, std::int32_t>{gid, std::numeric_limits<std::int32_t>::min()});
        for (; it != where_.end() && it->first == gid; ++it) {
            if (match(it->second))
                return it->second;
        }
        return -1;
    }

private:
    std::vector<std::pair<std::int64_t, std::int32_t>> where_; // (gid, local index), sorted
};

} // namespace

namespace {
std::size_t g_min_threaded = 2048;
} // namespace

void set_min_threaded_particles(std::size_t n) {
    g_min_threaded = n;
}
std::size_t min_threaded_particles() {
    return g_min_threaded;
}

// -------------------------------------------------------------------------------------------
// Set-up

Simulation::Simulation(const ModelConfig& config, LocalModel model, Comm& comm,
                       SetupOptions options)
    : config_(config), comm_(comm) {
    spacing_ = config.lattice.spacing;
    bounds_ = model.global_bounds;
    derive_micro_parameters(model);
    take_owned_particles(model);
    build_ghost_layer(model);
    take_bond_columns(model);
    build_bond_rows(model);
    release_model_bonds(model);
    allocate_bond_state(model);
    build_least_squares();
    compile_boundaries();
    apply_initial_conditions();
    release_setup(model, options);
    allocate_strain_and_shear_state();
    choose_time_step();
    runaway_energy_ = compute_runaway_energy();
}

// The bond materials' micro parameters (micro_params.hpp) and what they imply for the step.
void Simulation::derive_micro_parameters(const LocalModel& model) {
    const double alpha = lattice_alpha(config_.lattice, model.measured_alpha);
    bonds_.params = derive_bond_params(config_, alpha);
    // ν = 0.25 everywhere (k_s = 0) and no shear damage law: the strain has no effect on the
    // step (compute_forces).
    any_softening_ = std::any_of(bonds_.params.begin(), bonds_.params.end(),
                                 [](const BondParams& bp) { return bp.normal.softens(); });
    any_shear_law_ = std::any_of(bonds_.params.begin(), bonds_.params.end(),
                                 [](const BondParams& bp) { return bp.has_shear_law; });
    normal_only_ =
        std::all_of(bonds_.params.begin(), bonds_.params.end(),
                    [](const BondParams& bp) { return bp.ks == 0.0 && !bp.has_shear_law; });
}

void Simulation::take_owned_particles(LocalModel& model) {
    // 1. Owned particles.
    const std::size_t n = model.gid.size();
    particles_.n_owned = n;
    threaded_ = n >= g_min_threaded;
    particles_.gid = std::move(model.gid);
    particles_.x0 = std::move(model.x0);
    particles_.image.resize(n, Image{0, 0, 0});
    particles_.material.assign(std::move(model.material));
    particles_.radius.assign(std::move(model.radius));
    particles_.volume.assign(std::move(model.volume));
    // (u, v, f, strain and W are allocated in step 3, once the model's bond columns are gone)
    particles_.uses_shear_w = !normal_only_ && config_.solver.shear == ShearForm::Energy;
    {
        std::vector<double> mass(n);
        for (std::size_t i = 0; i < n; ++i)
            mass[i] = config_.materials.at(particles_.material[i]).density * particles_.volume[i];
        particles_.mass.assign(std::move(mass));
    }
}

void Simulation::build_ghost_layer(const LocalModel& model) {
    // 2. Ghost layer: wide enough for every bond partner and, with contact search, every
    //    particle within contact reach.
    double longest = 0, max_radius = 0;
    for (const Vec3& d : model.directions)
        longest = std::max(longest, norm(d));
    max_radius = particles_.radius.max();
    longest = comm_.max_of(longest);
    max_radius = comm_.max_of(max_radius);
    double reach = longest;
    if (config_.solver.new_contacts)
        reach = std::max(reach, 2.0 * max_radius + 0.5 * spacing_);
    ghost_width_ = reach * (1.0 + 1e-6) + 1e-9 * spacing_;
    halo_.build(particles_, model.subdomain, ghost_width_, comm_);
}

// The bond offsets taken over and the model's bond columns checked against them
// (Error(InvalidModel) if they do not match); the distinct reference vectors (BondVectors) are
// the model's directions.
void Simulation::take_bond_columns(LocalModel& model) {
    const std::size_t n = particles_.n_owned;
    bonds_.offset = std::move(model.bond_offset);
    const std::size_t nb = bonds_.offset.empty() ? 0 : bonds_.offset.back();
    const std::size_t partners = model.bond_partner_delta.empty() ? model.bond_partner.size()
                                                                  : model.bond_partner_delta.size();
    if (bonds_.offset.size() != n + 1 || partners != nb || model.bond_direction.size() != nb ||
        model.bond_material.size() != nb) {
        throw Error(ErrorCode::InvalidModel, "bond columns of " + std::to_string(nb) +
                                                 " copies do not match the bond offsets of " +
                                                 std::to_string(n) + " particles");
    }
    // The distinct reference vectors (BondVectors) are the model's directions.
    bonds_.d.table.clear();
    bonds_.d.table.reserve(model.directions.size());
    for (const Vec3& d : model.directions)
        bonds_.d.table.push_back({d, (1.0 / norm(d)) * d});
    // Bond materials (the model's packed column).
    const PackedColumn<std::uint32_t>& copy_type = model.bond_material;
    for (std::size_t k = 0; k < nb; ++k) {
        if (std::size_t(copy_type[k]) >= bonds_.params.size()) {
            throw Error(ErrorCode::InvalidModel,
                        "bond material " + std::to_string(copy_type[k]) + " of bond copy " +
                            std::to_string(k) + " is not one of the " +
                            std::to_string(bonds_.params.size()) + " materials");
        }
        if (copy_type.form() == PackedColumn<std::uint32_t>::Form::Uniform)
            break; // one value
    }
}

// Bond copies, resolving each partner to its owned or ghost local entry (the copy whose
// reference position is x_i + d: the right periodic image). SC-18 rows the structured kernels
// serve with partners at the lattice offsets keep no partner, vector or material of their own
// (Bonds, "lattice row"): only the other rows' are stored.
void Simulation::build_bond_rows(LocalModel& model) {
    const std::size_t n = particles_.n_owned;
    const std::size_t nb = bonds_.size();
    {
        const PackedColumn<std::uint32_t>& copy_type = model.bond_material;
        // SC-18: bond vectors snapped to the lattice's a·s (before the least-squares sets and
        // the time step use them), the particles the structured kernels may take marked.
        sc_setup(model.bond_direction, copy_type);
        const EntriesByGid entries(particles_.gid);
        const double tol = 1e-6 * spacing_;
        auto resolve = [&](std::size_t i, std::size_t k) {
            const Vec3& bond_d = bonds_.d.table[model.bond_direction[k]].d;
            const std::int64_t partner_gid = model.bond_partner_delta.empty()
                                                 ? model.bond_partner[k]
                                                 : particles_.gid[i] + model.bond_partner_delta[k];
            const Vec3 target = particles_.x0[i] + bond_d;
            // (the copy whose reference position is x_i + d: the right periodic image)
            const std::int32_t j = entries.find(partner_gid, [&](std::int32_t e) {
                const Vec3 diff = particles_.x0[e] - target;
                return std::fabs(diff[0]) <= tol && std::fabs(diff[1]) <= tol &&
                       std::fabs(diff[2]) <= tol;
            });
            if (j >= 0)
                return j;
            std::ostringstream msg;
            msg << "bond (" << particles_.gid[i] << ", " << partner_gid << "): particle "
                << partner_gid << " is neither owned by nor a ghost on rank " << comm_.rank()
                << " (ghost layer " << ghost_width_ << " m)";
            throw Error(ErrorCode::InvalidModel, msg.str());
        };
        sc_find_offsets(resolve);
        const bool compact = sc_regular_;
        std::vector<std::int32_t> row;
        if (compact) {
            // (one value while every row is a lattice row)
            bonds_.explicit_start.resize(n, Bonds::kLatticeRow);
        } else {
            bonds_.partner.resize(nb);
        }
        for (std::size_t i = 0; i < n; ++i) {
            const std::uint32_t o = bonds_.offset[i], end = bonds_.offset[i + 1];
            row.resize(end - o);
            for (std::uint32_t k = o; k < end; ++k)
                row[k - o] = resolve(i, k);
            if (!compact) {
                std::copy(row.begin(), row.end(), bonds_.partner.begin() + o);
                continue;
            }
            bool at_offsets = sc_class_[i] != sc::kGeneral;
            std::uint32_t m = at_offsets ? bonds_.lattice.mask[i] : 0;
            for (std::size_t s = 0; m != 0 && at_offsets; ++s, m &= m - 1) {
                at_offsets = std::int64_t(row[s]) ==
                             std::int64_t(i) + bonds_.lattice.off[std::size_t(__builtin_ctz(m))];
            }
            if (at_offsets)
                continue;
            bonds_.explicit_start.set(i, std::uint32_t(bonds_.partner.size()));
            bonds_.partner.insert(bonds_.partner.end(), row.begin(), row.end());
            model.bond_direction.append_to(bonds_.d.index, o, end);
            copy_type.append_to(bonds_.type, o, end);
        }
        if (compact) {
            bonds_.partner.shrink_to_fit();
            bonds_.d.index.shrink_to_fit();
            bonds_.type.shrink_to_fit();
        } else {
            bonds_.d.index = model.bond_direction.take_wide();
            bonds_.type.reserve(nb);
            copy_type.append_to(bonds_.type, 0, nb);
        }
    }
}

void Simulation::release_model_bonds(LocalModel& model) {
    // The model's bond columns are not needed any more: released before the per-bond state
    // is allocated (the set-up's memory peak).
    // (swap with empty vectors: `v = {}` would keep the capacity)
    std::vector<std::int64_t>().swap(model.bond_partner);
    model.bond_partner_delta.clear();
    model.bond_direction.clear();
    model.bond_material.clear();
}

void Simulation::allocate_bond_state(const LocalModel& model) {
    const std::size_t n = particles_.n_owned;
    const std::size_t nb = bonds_.size();
    // The state arrays, owned + ghost (f owned only); ε and W at the end of the set-up.
    particles_.u.assign(particles_.size(), Vec3{});
    particles_.v.assign(particles_.size(), Vec3{});
    particles_.f.assign(n, Vec3{});
    bonds_.state.assign(nb, kIntact);
    // D_n of an intact bond is 0 unless some law softens: then it is not stored.
    if (any_softening_)
        bonds_.damage_n.assign(nb, 0.0);
    // D_s only ever changes under a shear law: without one it is 0 and not stored.
    if (any_shear_law_)
        bonds_.damage_s.assign(nb, 0.0);
    const Sym6& e = config_.domain.macro_strain;
    has_macro_ = std::any_of(e.begin(), e.end(), [](double x) { return x != 0.0; });
    if (has_macro_) {
        bonds_.macro_du.assign(nb, Vec3{});
        const Vec3& period = model.subdomain.period;
        Bonds::RowScratch scratch;
        for (std::size_t i = 0; i < n; ++i) {
            const Bonds::Row r = bonds_.row(i, scratch);
            for (std::uint32_t k = bonds_.offset[i]; k < bonds_.offset[i + 1]; ++k) {
                const Image img = particles_.image[r.partner[k - bonds_.offset[i]]];
                const Vec3 shift{img[0] * period[0], img[1] * period[1], img[2] * period[2]};
                bonds_.macro_du[k] = mul(e, shift);
            }
        }
    }
    const bool friction = std::any_of(bonds_.params.begin(), bonds_.params.end(),
                                      [](const BondParams& bp) { return bp.friction > 0; });
    if (friction && config_.solver.contacts)
        bonds_.slip.assign(nb, Vec3{});
    need_ghost_v_ = friction && (config_.solver.contacts || config_.solver.new_contacts);
}

void Simulation::build_least_squares() {
    const std::size_t n = particles_.n_owned;
    // 4. Least-squares inverses over the intact bonds.
    particles_.lsq.assign(n, 0);
    particles_.a_inv_table.assign(1, Sym6{});
    lsq_entries_.clear();
    for (std::size_t i = 0; i < n; ++i)
        update_lsq(i);
    sc_classify();
}

void Simulation::release_setup(LocalModel& model, const SetupOptions& options) {
    // What only the set-up read is released before ε and W (the largest state arrays) are
    // allocated: the rest of the model, and the reference positions if not kept.
    model = LocalModel{};
    if (!options.keep_reference_positions && !config_.solver.new_contacts)
        std::vector<Vec3>().swap(particles_.x0);
#ifdef __GLIBC__
    // (the freed set-up columns are scattered through the heap: handed back to the system so
    // that they do not count on top of the state arrays; bench/README.md, "Figures quoted from
    // the code")
    malloc_trim(0);
#endif
}

void Simulation::allocate_strain_and_shear_state() {
    const std::size_t n = particles_.n_owned;
    // ε only where the step reads it: with normal springs only it enters nothing and is computed
    // on demand (update_strain, strain_rows). W of the energy shear form (shear_force_pass) only
    // when some bond has k_s.
    if (!normal_only_)
        particles_.strain.assign(particles_.size(), Sym6{});
    if (particles_.uses_shear_w) {
        particles_.shear_w.assign(particles_.size(), n);
        hold_skew_all();
    }
}

void Simulation::update_lsq(std::size_t i) {
    Sym6 a{};
    Bonds::RowScratch scratch;
    const Bonds::Row r = bonds_.row(i, scratch);
    const std::uint32_t o = bonds_.offset[i];
    for (std::uint32_t k = o; k < bonds_.offset[i + 1]; ++k) {
        if (bonds_.state[k] == kBroken)
            continue;
        add_self_outer(a, bonds_.d.table[r.dir[k - o]].d);
    }
    // An ill-conditioned set (docs/PHYSICS.md, "One step", 1.) has no strain: its inverse would
    // scale the symmetric part of the fit by 1/λ_min and stiffen the shear springs far past the
    // stable step the run was set up with.
    Sym6 inv{};
    if (min_eigenvalue(a) < kLsqMinEigenRatio * trace(a) / 3.0 || !invert_sym(a, inv)) {
        particles_.lsq[i] = 0;
        return;
    }
    // The entry with these bits, or a new one (serial: the table and its index are shared).
    std::array<std::uint64_t, 6> bits;
    std::memcpy(bits.data(), inv.data(), sizeof bits);
    const auto [at, added] =
        lsq_entries_.try_emplace(bits, std::uint32_t(particles_.a_inv_table.size()));
    if (added)
        particles_.a_inv_table.push_back(inv);
    particles_.lsq[i] = at->second;
}

void Simulation::restore_bond_states(std::size_t first, std::span<const std::int32_t> states) {
    if (first + states.size() > bonds_.state.size())
        throw Error(ErrorCode::Internal, "restore_bond_states: bond copies out of range");
    for (std::size_t c = 0; c < states.size(); ++c) {
        if (states[c] < kIntact || states[c] > kBroken)
            throw Error(ErrorCode::Internal, "restore_bond_states: not a bond state");
        bonds_.state[first + c] = static_cast<std::uint8_t>(states[c]);
    }
}

void Simulation::restore_damage_n(std::size_t first, std::span<const double> damage) {
    if (bonds_.damage_n.empty())
        return;
    if (first + damage.size() > bonds_.damage_n.size())
        throw Error(ErrorCode::Internal, "restore_damage_n: bond copies out of range");
    std::copy(damage.begin(), damage.end(), bonds_.damage_n.begin() + std::ptrdiff_t(first));
}

void Simulation::restore_damage_s(std::size_t first, std::span<const double> damage) {
    if (bonds_.damage_s.empty())
        return;
    if (first + damage.size() > bonds_.damage_s.size())
        throw Error(ErrorCode::Internal, "restore_damage_s: bond copies out of range");
    std::copy(damage.begin(), damage.end(), bonds_.damage_s.begin() + std::ptrdiff_t(first));
}

void Simulation::restore(const RestartState& s) {
    const std::size_t n = particles_.n_owned;
    if (s.u.size() != n || s.v.size() != n)
        throw Error(ErrorCode::Internal, "restore: displacements and velocities of " +
                                             std::to_string(n) + " owned particles expected");
    std::copy(s.u.begin(), s.u.end(), particles_.u.begin());
    std::copy(s.v.begin(), s.v.end(), particles_.v.begin());
    if (!bonds_.slip.empty())
        bonds_.slip.assign(s.bond_slip.begin(), s.bond_slip.end());
    // Contacts: each partner's local entry from its (global id, image).
    contacts_ = Contacts{};
    contacts_.built_step = s.contacts_built_step;
    if (!s.contact_offset.empty()) {
        const EntriesByGid entries(particles_.gid);
        contacts_.offset.assign(s.contact_offset.begin(), s.contact_offset.end());
        for (std::size_t k = 0; k < s.contact_partner.size(); ++k) {
            const Image img{std::int8_t(s.contact_image[k][0]), std::int8_t(s.contact_image[k][1]),
                            std::int8_t(s.contact_image[k][2])};
            const std::int32_t found = entries.find(
                s.contact_partner[k], [&](std::int32_t e) { return particles_.image[e] == img; });
            if (found < 0) {
                throw Error(ErrorCode::InvalidResult, "checkpoint contact partner " +
                                                          std::to_string(s.contact_partner[k]) +
                                                          " is not on this rank");
            }
            contacts_.partner.push_back(found);
            contacts_.partner_gid.push_back(s.contact_partner[k]);
            contacts_.partner_image.push_back(img);
        }
        contacts_.slip.assign(s.contact_slip.begin(), s.contact_slip.end());
        contacts_.u_at_build.assign(s.contact_u_at_build.begin(), s.contact_u_at_build.end());
    }
    step_ = s.step;
    rebuild_least_squares();
}

void Simulation::rebuild_least_squares() {
    broken_local_ = 0;
    for (std::size_t i = 0; i < particles_.n_owned; ++i) {
        for (std::uint32_t k = bonds_.offset[i]; k < bonds_.offset[i + 1]; ++k) {
            if (bonds_.state[k] != kIntact)
                ++broken_local_;
        }
        update_lsq(i);
    }
    sc_classify();
    if (particles_.uses_shear_w)
        hold_skew_all();
}

bool Simulation::lsq_anisotropic(std::size_t i) const {
    const Sym6& a = particles_.a_inv(i);
    return !(a[0] == a[1] && a[1] == a[2] && a[3] == 0.0 && a[4] == 0.0 && a[5] == 0.0);
}

void Simulation::hold_skew_all() {
    ShearWField& w = particles_.shear_w;
    const std::size_t n = particles_.n_owned;
    for (std::size_t i = 0; i < n; ++i) {
        if (lsq_anisotropic(i))
            w.hold(i);
    }
    w.renumber();
    skew_near_.assign(w.held.size(), 0);
    std::uint64_t* const near = skew_near_.data();
    const std::size_t words = skew_near_.size();
#pragma omp parallel for schedule(static) if (threaded_)
    for (std::size_t word = 0; word < words; ++word) {
        std::uint64_t bits = 0;
        Bonds::RowScratch scratch;
        for (std::size_t i = 64 * word; i < std::min(n, 64 * word + 64); ++i) {
            bool near_i = w.is_held(i);
            const Bonds::Row r = bonds_.row(i, scratch);
            for (std::uint32_t k = 0; k < bonds_.offset[i + 1] - bonds_.offset[i] && !near_i; ++k) {
                const std::size_t j = std::size_t(r.partner[k]);
                near_i = j >= n || w.is_held(j);
            }
            if (near_i)
                bits |= std::uint64_t(1) << (i - 64 * word);
        }
        near[word] = bits;
    }
}

void Simulation::hold_skew(std::size_t i) {
    ShearWField& w = particles_.shear_w;
    if (w.is_held(i) || !lsq_anisotropic(i))
        return;
    w.hold(i);
    skew_near_[i >> 6] |= std::uint64_t(1) << (i & 63);
    Bonds::RowScratch scratch;
    const Bonds::Row r = bonds_.row(i, scratch);
    for (std::uint32_t k = 0; k < bonds_.offset[i + 1] - bonds_.offset[i]; ++k) {
        const std::size_t j = std::size_t(r.partner[k]);
        if (j < particles_.n_owned)
            skew_near_[j >> 6] |= std::uint64_t(1) << (j & 63);
    }
    skew_renumber_ = true;
}

void Simulation::add_skew_shear(std::size_t i) {
    const ShearWField& w = particles_.shear_w;
    const std::uint8_t* const state = bonds_.state.data();
    Vec3 force{}, sum_d{};
    bool any = false;
    auto bond = [&](std::uint32_t k, std::size_t j, const Vec3& d) {
        if (state[k] == kBroken)
            return;
        sum_d += d;
        const double* p = w.skew_of(j);
        if (p == nullptr)
            return;
        const Vec3 kj{p[0], p[1], p[2]};
        if (is_zero(kj))
            return;
        force += skew_mul(kj, d);
        any = true;
    };
    const std::uint32_t o = bonds_.offset[i];
    if (bonds_.lattice_row(i)) {
        // (row() without its scratch: copy k of the row is the k-th direction in the mask)
        std::uint32_t k = o;
        for (std::uint32_t m = bonds_.lattice.mask[i]; m != 0; m &= m - 1, ++k) {
            const std::size_t dir = std::size_t(std::countr_zero(m));
            bond(k, std::size_t(std::int64_t(i) + bonds_.lattice.off[dir]),
                 bonds_.d.table[bonds_.lattice.entry[dir]].d);
        }
    } else {
        Bonds::RowScratch scratch;
        const Bonds::Row r = bonds_.row(i, scratch);
        for (std::uint32_t k = o; k < bonds_.offset[i + 1]; ++k) {
            bond(k, std::size_t(r.partner[k - o]), bonds_.d.table[r.dir[k - o]].d);
        }
    }
    const Vec3 ki = w.skew_value(i);
    if (!is_zero(ki)) {
        force += skew_mul(ki, sum_d);
        any = true;
    }
    if (any)
        particles_.f[i] += force;
}

void Simulation::compile_boundaries() {
    bcs_.clear();
    for (const BoundaryConfig& bc : config_.boundaries) {
        CompiledBoundary cb;
        cb.config = bc;
        for (std::size_t i = 0; i < particles_.n_owned; ++i) {
            if (region_contains(bc.region, particles_.x0[i], bounds_, spacing_)) {
                cb.particles.push_back(static_cast<std::int32_t>(i));
            }
        }
        cb.global_count = comm_.sum_of(static_cast<std::int64_t>(cb.particles.size()));
        if (bc.type == BoundaryType::Pressure || bc.type == BoundaryType::Viscous) {
            for (std::int32_t i : cb.particles) {
                double a = 0;
                if (bc.area_per_particle) {
                    a = *bc.area_per_particle;
                } else if (config_.lattice.type == LatticeType::SC18) {
                    a = spacing_ * spacing_;
                } else {
                    a = std::cbrt(particles_.volume[i]) * std::cbrt(particles_.volume[i]);
                }
                cb.area.push_back(a);
                if (bc.type == BoundaryType::Viscous) {
                    const MaterialConfig& m = config_.materials[particles_.material[i]];
                    cb.zp.push_back(m.density * p_wave_speed(m) * a);
                    cb.zs.push_back(m.density * s_wave_speed(m) * a);
                }
            }
        }
        const double vn = norm(bc.velocity);
        if (vn > 0)
            cb.direction = (1.0 / vn) * bc.velocity;
        bcs_.push_back(std::move(cb));
    }

    // Particles whose velocity some boundary may prescribe (integrate's fused pass skips them).
    prescribed_.assign(particles_.n_owned, 0);
    prescribed_list_.clear();
    for (const CompiledBoundary& cb : bcs_) {
        if (cb.config.type != BoundaryType::Fixed && cb.config.type != BoundaryType::Velocity)
            continue;
        for (std::int32_t i : cb.particles)
            prescribed_[std::size_t(i)] = 1;
    }
    for (std::size_t i = 0; i < particles_.n_owned; ++i) {
        if (prescribed_[i])
            prescribed_list_.push_back(std::int32_t(i));
    }

    // Probes: the particle nearest to each probe position, ties to the smaller id.
    probe_owner_.clear();
    probe_gid_.clear();
    for (const ProbeConfig& pr : config_.output.probes) {
        double best = std::numeric_limits<double>::max();
        std::int64_t best_gid = std::numeric_limits<std::int64_t>::max();
        std::int32_t best_i = -1;
        for (std::size_t i = 0; i < particles_.n_owned; ++i) {
            const Vec3 dx = particles_.x0[i] - pr.position;
            const double d2 = dot(dx, dx);
            if (d2 < best || (d2 == best && particles_.gid[i] < best_gid)) {
                best = d2;
                best_gid = particles_.gid[i];
                best_i = static_cast<std::int32_t>(i);
            }
        }
        const double global_best = comm_.min_of(best);
        const double my_gid = best == global_best ? double(best_gid) : 9.0e18;
        const double global_gid = comm_.min_of(my_gid);
        std::vector<std::int32_t> owner;
        if (best_i >= 0 && best == global_best && double(best_gid) == global_gid) {
            owner.push_back(best_i);
        }
        probe_owner_.push_back(owner);
        probe_gid_.push_back(static_cast<std::int64_t>(global_gid));
    }
}

void Simulation::apply_initial_conditions() {
    for (const InitialCondition& ic : config_.initial) {
        for (std::size_t i = 0; i < particles_.n_owned; ++i) {
            if (region_contains(ic.region, particles_.x0[i], bounds_, spacing_)) {
                particles_.u[i] = ic.displacement;
                particles_.v[i] = ic.velocity;
            }
        }
    }
}

// -------------------------------------------------------------------------------------------
// Time step

// The iterate x lives in the owned displacements (K x = −f of the linearised compute_forces, as
// apply_stiffness), so the iteration holds two per-particle sums of its own and, only when the
// initial displacement is not all +0, a copy of it (set-up memory).
double Simulation::power_iteration_lambda(int iterations) {
    const std::size_t n = particles_.n_owned;
    const bool zero_u = std::all_of(particles_.u.begin(), particles_.u.begin() + std::ptrdiff_t(n),
                                    [](const Vec3& v) {
                                        return std::bit_cast<std::uint64_t>(v[0]) == 0 &&
                                               std::bit_cast<std::uint64_t>(v[1]) == 0 &&
                                               std::bit_cast<std::uint64_t>(v[2]) == 0;
                                    });
    std::vector<Vec3> saved;
    if (!zero_u)
        saved.assign(particles_.u.begin(), particles_.u.begin() + std::ptrdiff_t(n));
    Vec3* const x = particles_.u.data();
    for (std::size_t i = 0; i < n; ++i) {
        x[i] = {unit_hash(particles_.gid[i], 0), unit_hash(particles_.gid[i], 1),
                unit_hash(particles_.gid[i], 2)};
    }
    double lambda = 0;
    for (int it = 0; it < iterations; ++it) {
        compute_forces(false, true);
        // xᵀKx and xᵀMx, terms computed where summed (no per-particle arrays)
        const auto s = reproducible_sums_of(comm_, 2, n, [&](std::size_t c, std::size_t i) {
            return c == 0 ? dot(x[i], -1.0 * particles_.f[i])
                          : particles_.mass[i] * dot(x[i], x[i]);
        });
        if (s[1] > 0)
            lambda = std::max(lambda, s[0] / s[1]);
        // x ← M⁻¹ K x normalised by its largest component (an exact global max).
        double big = 0;
        for (std::size_t i = 0; i < n; ++i) {
            const double w = 1.0 / particles_.mass[i];
            x[i] = w * (-1.0 * particles_.f[i]);
            big = std::max({big, std::fabs(x[i][0]), std::fabs(x[i][1]), std::fabs(x[i][2])});
        }
        big = comm_.max_of(big);
        if (!(big > 0))
            break;
        for (std::size_t i = 0; i < n; ++i)
            x[i] = (1.0 / big) * x[i];
    }
    if (zero_u) {
        std::fill(particles_.u.begin(), particles_.u.begin() + std::ptrdiff_t(n), Vec3{});
    } else {
        std::copy(saved.begin(), saved.end(), particles_.u.begin());
    }
    return lambda;
}

void Simulation::choose_time_step() {
    // Power iteration on the real (linearised) force routine: the largest eigenvalue λ of
    // M⁻¹K, Δt_crit = 2/√λ with λ raised by 2 % for the iteration's shortfall.
    const double lambda = power_iteration_lambda(50);
    double crit =
        lambda > 0 ? 2.0 / std::sqrt(1.02 * lambda) : std::numeric_limits<double>::infinity();
    std::string source = "power iteration on the model (50 iterations, +2 % margin)";
    // SC-18 with 0 ≤ ν: the Bloch analysis gives ω²_max = 12 k_n/m in the bulk, so
    // Δt_crit = √(m / (3 k_n)) (docs/PHYSICS.md). Per particle with its stiffest bond.
    const bool sc = config_.lattice.type == LatticeType::SC18;
    const bool nonneg = std::all_of(config_.materials.begin(), config_.materials.end(),
                                    [](const MaterialConfig& m) { return m.poisson_ratio >= 0; });
    if (sc && nonneg) {
        double closed = std::numeric_limits<double>::infinity();
        for (std::size_t i = 0; i < particles_.n_owned; ++i) {
            double kn = 0;
            Bonds::RowScratch scratch;
            const Bonds::Row r = bonds_.row(i, scratch);
            for (std::uint32_t k = bonds_.offset[i]; k < bonds_.offset[i + 1]; ++k) {
                kn = std::max(kn, bonds_.params[r.type[k - bonds_.offset[i]]].kn);
            }
            if (kn > 0)
                closed = std::min(closed, std::sqrt(particles_.mass[i] / (3.0 * kn)));
        }
        closed = comm_.min_of(closed);
        // The Rayleigh quotient never exceeds λ_max, so without its margin the power iteration
        // bounds Δt_crit from above; the closed form is exact in the bulk.
        const double unmargined = lambda > 0 ? 2.0 / std::sqrt(lambda) : crit;
        if (closed <= unmargined) {
            crit = closed;
            source = "SC-18 Bloch bound sqrt(m / (3 k_n))";
        }
    }
    if (!std::isfinite(crit)) {
        throw Error(ErrorCode::InvalidModel,
                    "cannot choose a time step: the model has no bonds (no stiffness)");
    }
    dt_info_.critical = crit;
    dt_info_.source = source;
    if (config_.solver.dt) {
        const double dt = *config_.solver.dt;
        if (dt > crit) {
            std::ostringstream msg;
            msg.precision(6);
            msg << "solver.dt: " << dt << " s is above the stable limit dt_crit = " << crit
                << " s (" << source << "); use dt <= " << crit
                << " s, or leave solver.dt out to run at dt_safety x dt_crit";
            throw Error(ErrorCode::Unstable, msg.str());
        }
        dt_info_.dt = dt;
    } else {
        dt_info_.dt = config_.solver.dt_safety * crit;
    }
}

double Simulation::compute_runaway_energy() {
    // v_max: the largest speed the model starts with or prescribes, and gravity's over the run.
    double v_max = 0;
    for (const InitialCondition& ic : config_.initial)
        v_max = std::max(v_max, norm(ic.velocity));
    for (const BoundaryConfig& b : config_.boundaries) {
        if (b.type == BoundaryType::Velocity)
            v_max = std::max(v_max, norm(b.velocity));
    }
    const double g = norm(config_.solver.gravity);
    if (g > 0) {
        const double duration = config_.solver.steps ? double(*config_.solver.steps) * dt_info_.dt
                                                     : config_.solver.duration.value_or(0.0);
        v_max = std::max(v_max, g * duration);
    }
    // Σ E_i V_i and Σ m_i, exact (the same bits on every rank count).
    const std::size_t n = particles_.n_owned;
    const auto s = reproducible_sums_of(comm_, 2, n, [&](std::size_t c, std::size_t i) {
        return c == 0 ? config_.materials[std::size_t(particles_.material[i])].youngs_modulus *
                            particles_.volume[i]
                      : particles_.mass[i];
    });
    return kRunawayFactor * (s[0] + s[1] * v_max * v_max);
}

std::string Simulation::divergence(const HistoryRow& row) const {
    for (std::size_t c = 0; c < row.values.size(); ++c) {
        if (std::isfinite(row.values[c]))
            continue;
        const auto columns = history_columns();
        std::ostringstream msg;
        msg << "the run diverged at step " << row.step << " (t = " << row.time
            << " s): " << (c < columns.size() ? columns[c] : "history column " + std::to_string(c))
            << " is " << row.values[c];
        return msg.str();
    }
    if (row.values.size() >= 2) {
        const double ke = row.values[0], se = row.values[1];
        if (std::fabs(ke) + std::fabs(se) > runaway_energy_) {
            std::ostringstream msg;
            msg.precision(6);
            msg << "the run diverged at step " << row.step << " (t = " << row.time
                << " s): kinetic energy " << ke << " J and strain energy " << se
                << " J exceed the runaway bound " << runaway_energy_ << " J (" << kRunawayFactor
                << " x (sum of E V + total mass x v_max^2))";
            return msg.str();
        }
    }
    return {};
}

// -------------------------------------------------------------------------------------------
// The step

Simulation::ThreadSums& Simulation::thread_sums() {
#ifdef _OPENMP
    return rec_sums_[std::size_t(omp_get_thread_num())];
#else
    return rec_sums_[0];
#endif
}

void Simulation::step(bool record) {
    if (record) {
#ifdef _OPENMP
        rec_sums_.assign(std::size_t(omp_get_max_threads()), ThreadSums{});
#else
        rec_sums_.assign(1, ThreadSums{});
#endif
    }
    compute_forces(record, false);
    integrate(record);
    commit_breaks();
    if (record) {
        have_record_ = true;
        record_step_ = step_;
    }
    ++step_;
}

void Simulation::update_strain() {
    {
        ScopedTimer t(timers_.halo);
        halo_.forward_displacement(particles_, comm_, false);
    }
    if (particles_.strain.size() != particles_.size())
        particles_.strain.assign(particles_.size(), Sym6{});
    strain_pass();
    ScopedTimer t(timers_.halo);
    halo_.forward_strain(particles_, comm_);
}

void Simulation::prepare_strain_rows() {
    ScopedTimer t(timers_.halo);
    halo_.forward_displacement(particles_, comm_, false);
}

void Simulation::strain_rows(std::size_t first, std::span<Sym6> out) const {
    if (first > particles_.n_owned || out.size() > particles_.n_owned - first) {
        throw Error(ErrorCode::Internal,
                    "strain rows " + std::to_string(first) + "+" + std::to_string(out.size()) +
                        " of " + std::to_string(particles_.n_owned) + " owned particles");
    }
    const bool threads = threaded_ && out.size() >= g_min_threaded;
#pragma omp parallel for schedule(static) if (threads)
    for (std::size_t r = 0; r < out.size(); ++r)
        out[r] = strain_of(first + r);
}

// ε_i = sym(B_i A_i⁻¹), B_i = Σ_j Δu_ij ⊗ x_ij over the intact bonds in bond order (eq. 1), from
// the current u (ghosts' u forwarded). The general loop's operations: the structured kernels
// store the same bits (tests/solver/test_structured.cpp).
Sym6 Simulation::strain_of(std::size_t i) const {
    if (!particles_.lsq_ok(i))
        return Sym6{};
    const std::uint32_t* const offset = bonds_.offset.data();
    const std::uint8_t* const state = bonds_.state.data();
    const BondGeometry* const geom = bonds_.d.table.data();
    const Vec3* const u = particles_.u.data();
    Mat3 bmat{};
    const Vec3 ui = u[i];
    Bonds::RowScratch scratch;
    const Bonds::Row r = bonds_.row(i, scratch);
    const std::uint32_t o = offset[i];
    for (std::uint32_t k = o; k < offset[i + 1]; ++k) {
        if (state[k] == kBroken)
            continue;
        Vec3 du = u[r.partner[k - o]] - ui;
        if (has_macro_)
            du += bonds_.macro_du[k];
        add_outer(bmat, du, geom[r.dir[k - o]].d);
    }
    return sym_product(bmat, particles_.a_inv(i));
}

void Simulation::compute_forces(bool record, bool linear) {
    const bool need_v = !linear && need_ghost_v_;
    {
        ScopedTimer t(timers_.halo);
        halo_.forward_displacement(particles_, comm_, need_v);
    }
    if (normal_only_) {
        // k_s = 0 and no shear law: the bond strain enters no force, no energy and no damage
        // (eqs. 5–6 vanish identically), so the strain pass, both strain/shear-state halos and
        // the shear-force pass are skipped; the strain is computed on demand (update_strain).
        if (const BondPassFlags flags = bond_pass_flags(record, linear); flags.forces_only()) {
            bond_pass<false, true>(flags);
        } else {
            bond_pass<false, false>(flags);
        }
    } else {
        strain_pass();
        {
            ScopedTimer t(timers_.halo);
            halo_.forward_strain(particles_, comm_);
        }
        if (const BondPassFlags flags = bond_pass_flags(record, linear); flags.forces_only()) {
            bond_pass<true, true>(flags);
        } else {
            bond_pass<true, false>(flags);
        }
        if (config_.solver.shear == ShearForm::Energy) {
            {
                ScopedTimer t(timers_.halo);
                halo_.forward_shear_state(particles_, comm_);
            }
            shear_force_pass();
        }
    }
    if (!linear && config_.solver.new_contacts)
        contact_pass(record);
    if (!linear)
        external_forces(record);
}

void Simulation::strain_pass() {
    ScopedTimer t(timers_.strain);
    const std::size_t n = particles_.n_owned;
    const bool sc = sc_on_ && !has_macro_; // the structured kernel takes its particles
    const std::size_t general = sc && sc_general_ == 0 ? 0 : n; // (none left to the loop)
#pragma omp parallel for schedule(static) if (threaded_ && general > 0)
    for (std::size_t i = 0; i < general; ++i) {
        if (sc && sc_class_[i] != sc::kGeneral)
            continue;
        particles_.strain[i] = strain_of(i);
    }
    if (sc)
        sc_strain_pass();
}

// kShear = false only when normal_only_ (every k_s = 0, no shear law): the shear deformation
// û_s (eq. 6), the shear force k_s(1 − D)û_s (eq. 5) and the energy-form τ_i are all exactly
// zero there and are not computed; the normal spring (eq. 4), damage (eqs. 7–11) and contacts
// are evaluated with the same operations in the same order as with kShear = true.
BondPassFlags Simulation::bond_pass_flags(bool record, bool linear) const {
    BondPassFlags f;
    f.record = record;
    f.linear = linear;
    f.energy_form = config_.solver.shear == ShearForm::Energy;
    f.contacts = config_.solver.contacts && !linear;
    f.macro = has_macro_;
    f.slip = !bonds_.slip.empty();
    f.virial = measure_virial_;
    return f;
}

// kForcesOnly: the common step (BondPassFlags::forces_only), compiled with the branches of the
// flags it excludes gone: they are constants (false) below, the same operations on the values
// that remain (the same bits).
template <bool kShear, bool kForcesOnly> void Simulation::bond_pass(const BondPassFlags& flags) {
    ScopedTimer t(timers_.bonds);
    const std::size_t n = particles_.n_owned;
    const bool record = !kForcesOnly && flags.record;
    const bool linear = !kForcesOnly && flags.linear;
    const bool energy_form = flags.energy_form;
    const bool contacts = flags.contacts;
    const bool macro = !kForcesOnly && flags.macro;
    const bool slip = !kForcesOnly && flags.slip;
    const bool virial = !kForcesOnly && flags.virial;
    if (virial)
        virial_.assign(n, Mat3{});
    const double dt = dt_info_.dt;
    const std::uint32_t* const offset = bonds_.offset.data();
    std::uint8_t* const state = bonds_.state.data();
    const BondGeometry* const geom = bonds_.d.table.data();
    const BondParams* const params = bonds_.params.data();
    const Vec3* const u = particles_.u.data();
    const Sym6* const strain = particles_.strain.data();
    std::int64_t broke = 0;
    // The structured kernels take their particles unless the virial is measured or there is a
    // macroscopic strain or friction slip (structured.cpp).
    const bool sc = sc_on_ && !measure_virial_ && !has_macro_ && bonds_.slip.empty();
    const std::size_t general = sc && sc_general_ == 0 ? 0 : n; // (none left to the loop)
#pragma omp parallel for schedule(static) reduction(+ : broke) if (threaded_ && general > 0)
    for (std::size_t i = 0; i < general; ++i) {
        if (sc && sc_class_[i] != sc::kGeneral)
            continue;
        Vec3 force{};
        Sym6 tau{};
        double energy = 0;
        Mat3 vir{};
        const Vec3 ui = u[i];
        Sym6 ei{};
        if constexpr (kShear)
            ei = strain[i];
        Bonds::RowScratch scratch;
        const Bonds::Row r = bonds_.row(i, scratch);
        const std::uint32_t o = offset[i];
        for (std::uint32_t k = o; k < offset[i + 1]; ++k) {
            const std::int32_t j = r.partner[k - o];
            const BondGeometry& g = geom[r.dir[k - o]];
            const Vec3 d = g.d;
            const Vec3 nrm = g.n; // (1/|d|) d
            Vec3 du = u[j] - ui;
            if (macro)
                du += bonds_.macro_du[k];
            const double un = dot(du, nrm); // normal deformation (m), > 0 in tension
            const BondParams& bp = params[r.type[k - o]];
            Vec3 fk{};
            if (state[k] == kIntact) {
                double dn = any_softening_ ? bonds_.damage_n[k] : 0.0;
                if constexpr (kShear) {
                    // Shear deformation from the bond strain (eq. 6): û_s = ε_b d − (n·ε_b d) n.
                    // ε_b d = ½ ((ε_i + ε_j) d): the ½ applied to the 3 components of the
                    // product instead of the 6 of the sum (an exact scaling either way).
                    const Vec3 w = 0.5 * mul(ei + strain[j], d);
                    const Vec3 us = w - dot(w, nrm) * nrm;
                    // D_s only ever changes under a shear law: without one it is 0 (not read).
                    double ds = any_shear_law_ ? bonds_.damage_s[k] : 0.0;
                    if (!linear) {
                        if (un > 0 && bp.normal.can_break()) {
                            dn = std::max(dn, bp.normal.damage(un)); // eqs. 7–11, irreversible
                            if (any_softening_)
                                bonds_.damage_n[k] = dn;
                        }
                        if (bp.has_shear_law) {
                            ds = std::max(ds, bp.shear.damage(norm(us)));
                            bonds_.damage_s[k] = ds;
                        }
                        if (dn >= 1.0 || ds >= 1.0) {
                            state[k] = kBrokenNow;
                            ++broke;
                        }
                    }
                    if (state[k] == kIntact) {
                        // Normal spring (eq. 4): secant (1 − D) k_n in tension, elastic in
                        // compression (the linearised operator keeps the secant either way).
                        const double kn_eff = (un > 0 || linear) ? (1.0 - dn) * bp.kn : bp.kn;
                        const double fn = kn_eff * un;
                        fk = fn * nrm;
                        const double ks_eff = (1.0 - std::max(dn, ds)) * bp.ks;
                        if (energy_form) {
                            add_sym_outer(tau, 0.5 * ks_eff, us, d);
                        } else {
                            fk += ks_eff * us; // eq. 5 as a pair force
                        }
                        if (record)
                            energy += 0.5 * (0.5 * fn * un + 0.5 * ks_eff * dot(us, us));
                    }
                } else {
                    // Without a shear law D_s stays 0, so only D_n can break the bond.
                    if (!linear && un > 0 && bp.normal.can_break()) {
                        dn = std::max(dn, bp.normal.damage(un)); // eqs. 7–11, irreversible
                        if (any_softening_)
                            bonds_.damage_n[k] = dn;
                        if (dn >= 1.0) {
                            state[k] = kBrokenNow;
                            ++broke;
                        }
                    }
                    if (state[k] == kIntact) {
                        const double kn_eff = (un > 0 || linear) ? (1.0 - dn) * bp.kn : bp.kn;
                        const double fn = kn_eff * un;
                        fk = fn * nrm; // eq. 4; the shear terms are exactly 0 (k_s = 0)
                        if (record)
                            energy += 0.5 * (0.5 * fn * un);
                    }
                }
            }
            if (state[k] != kIntact && contacts && un < 0) {
                // A broken bond is a compression-only contact with the normal stiffness.
                const double fn = bp.kn * un;
                fk = fn * nrm;
                if (slip && bp.friction > 0) {
                    // Incremental tangential spring (stiffness k_n) capped by Coulomb.
                    const Vec3 dv = particles_.v[j] - particles_.v[i];
                    const Vec3 dvt = dv - dot(dv, nrm) * nrm;
                    Vec3 s = bonds_.slip[k];
                    s = s - dot(s, nrm) * nrm;
                    s += dt * dvt;
                    Vec3 ft = bp.kn * s;
                    const double cap = bp.friction * std::fabs(fn);
                    const double ftn = norm(ft);
                    if (ftn > cap && ftn > 0) {
                        ft = (cap / ftn) * ft;
                        s = (1.0 / bp.kn) * ft;
                    }
                    bonds_.slip[k] = s;
                    fk += ft;
                }
                if (record)
                    energy += 0.5 * 0.5 * fn * un;
            } else if (state[k] != kIntact && slip) {
                bonds_.slip[k] = Vec3{};
            }
            force += fk;
            if (virial)
                add_outer(vir, 0.5 * fk, d);
        }
        particles_.f[i] = force;
        if constexpr (kShear) {
            if (energy_form) {
                particles_.shear_w.set(i, particles_.lsq_ok(i) ? product(tau, particles_.a_inv(i))
                                                               : Mat3{});
            }
        }
        if (record)
            thread_sums().strain.add(energy);
        if (virial)
            virial_[i] = vir;
    }
    if (sc)
        broke += sc_bond_pass<kShear>(flags.linear, flags.record);
    if (broke > 0)
        breaks_pending_ = true;
}

void Simulation::shear_force_pass() {
    ScopedTimer t(timers_.shear);
    const std::size_t n = particles_.n_owned;
    const bool virial = measure_virial_;
    const std::uint32_t* const offset = bonds_.offset.data();
    const std::uint8_t* const state = bonds_.state.data();
    const BondGeometry* const geom = bonds_.d.table.data();
    const ShearWField& w = particles_.shear_w;
    const bool sc = sc_on_ && !virial; // the structured kernel takes its particles
    const std::size_t general = sc && sc_general_ == 0 ? 0 : n; // (none left to the loop)
#pragma omp parallel for schedule(static) if (threaded_ && general > 0)
    for (std::size_t i = 0; i < general; ++i) {
        if (sc && sc_class_[i] != sc::kGeneral)
            continue;
        // Energy-consistent shear force: F_i = −∂E_s/∂u_i = Σ_j (W_i + W_j) x_ij over the bonds
        // of the least-squares set (docs/PHYSICS.md, "Shear forces"), with W = S + K (S
        // symmetric, K skew, ShearWField), evaluated as f_i += Σ_j S_j x_ij + S_i Σ_j x_ij (one
        // matrix-vector product per bond, not two), then f_i += Σ_j K_j x_ij + K_i Σ_j x_ij over
        // the non-zero K (add_skew_shear): the same bits on every path.
        Vec3 force{}, sum_d{};
        const Sym6 si = w.sym_of(i);
        Mat3 vir{}, wi{};
        if (virial)
            wi = w.get(i);
        Bonds::RowScratch scratch;
        const Bonds::Row r = bonds_.row(i, scratch);
        const std::uint32_t o = offset[i];
        for (std::uint32_t k = o; k < offset[i + 1]; ++k) {
            if (state[k] == kBroken)
                continue;
            const Vec3& d = geom[r.dir[k - o]].d;
            const std::size_t j = std::size_t(r.partner[k - o]);
            force += mul(w.sym_of(j), d);
            sum_d += d;
            if (virial)
                add_outer(vir, 0.5 * mul(wi + w.get(j), d), d);
        }
        force += mul(si, sum_d);
        particles_.f[i] += force;
        add_skew_shear(i);
        if (virial)
            virial_[i] = virial_[i] + vir;
    }
    if (sc) {
        sc_shear_pass();
        // the skew parts of the structured particles next to an anisotropic A⁻¹ or a ghost
        const std::uint64_t* const near = skew_near_.data();
        const std::size_t words = skew_near_.size();
        const std::uint8_t* const cls = sc_class_.data();
#pragma omp parallel for schedule(static) if (threaded_)
        for (std::size_t word = 0; word < words; ++word) {
            for (std::uint64_t bits = near[word]; bits != 0; bits &= bits - 1) {
                const std::size_t i = 64 * word + std::size_t(std::countr_zero(bits));
                if (cls[i] != 0)
                    add_skew_shear(i);
            }
        }
    }
}

void Simulation::external_forces(bool record) {
    ScopedTimer t(timers_.external);
    const double time = double(step_) * dt_info_.dt;
    const Vec3 g = config_.solver.gravity;
    const bool gravity = g[0] != 0 || g[1] != 0 || g[2] != 0;
    const std::size_t n = particles_.n_owned;
    if (gravity) {
        for (std::size_t i = 0; i < n; ++i)
            particles_.f[i] += particles_.mass[i] * g;
    }
    if (record) {
        rec_reaction_.assign(bcs_.size(), {});
        rec_mean_u_.assign(bcs_.size(), {});
    }
    for (std::size_t b = 0; b < bcs_.size(); ++b) {
        CompiledBoundary& cb = bcs_[b];
        const BoundaryConfig& bc = cb.config;
        const bool applied = bc.type == BoundaryType::Pressure || bc.type == BoundaryType::Viscous;
        if (record && applied)
            rec_reaction_[b].assign(3 * cb.particles.size(), 0.0);
        for (std::size_t k = 0; k < cb.particles.size() && applied; ++k) {
            const auto i = cb.particles[k];
            Vec3 load{};
            if (bc.type == BoundaryType::Pressure) {
                load = (-interpolate(bc.pressure, time) * cb.area[k]) * bc.normal;
            } else {
                const Vec3 vi = particles_.v[i];
                const double vn = dot(vi, bc.normal);
                const Vec3 vt = vi - vn * bc.normal;
                load = -1.0 * ((cb.zp[k] * vn) * bc.normal + cb.zs[k] * vt);
            }
            particles_.f[i] += load;
            if (record) {
                for (int c = 0; c < 3; ++c)
                    rec_reaction_[b][3 * k + c] = load[c];
            }
        }
    }
    if (record) {
        // Fixed/velocity boundaries: the reaction, the force the boundary exerts on the body
        // (minus every other force on its particles, before damping). All: mean displacement.
        for (std::size_t b = 0; b < bcs_.size(); ++b) {
            const CompiledBoundary& cb = bcs_[b];
            const bool applied =
                cb.config.type == BoundaryType::Pressure || cb.config.type == BoundaryType::Viscous;
            auto& r = rec_reaction_[b];
            auto& mu = rec_mean_u_[b];
            if (!applied)
                r.resize(3 * cb.particles.size());
            mu.resize(3 * cb.particles.size());
            for (std::size_t k = 0; k < cb.particles.size(); ++k) {
                const auto i = cb.particles[k];
                for (int c = 0; c < 3; ++c) {
                    if (!applied)
                        r[3 * k + c] = -particles_.f[i][c];
                    mu[3 * k + c] = particles_.u[i][c] / double(cb.global_count);
                }
            }
        }
    }
    // Damping (quasi-static runs), applied to the unbalanced force with v^{n−½}.
    if (config_.solver.damping == DampingType::Local) {
        const double a = config_.solver.damping_alpha;
#pragma omp parallel for schedule(static) if (threaded_)
        for (std::size_t i = 0; i < n; ++i) {
            for (int c = 0; c < 3; ++c) {
                const double vc = particles_.v[i][c];
                const double s = vc > 0 ? 1.0 : (vc < 0 ? -1.0 : 0.0);
                particles_.f[i][c] -= a * std::fabs(particles_.f[i][c]) * s;
            }
        }
    } else if (config_.solver.damping == DampingType::Viscous) {
        const double c = config_.solver.damping_c;
#pragma omp parallel for schedule(static) if (threaded_)
        for (std::size_t i = 0; i < n; ++i)
            particles_.f[i] -= (c * particles_.mass[i]) * particles_.v[i];
    }
}

void Simulation::prescribe_velocities(double t_half) {
    for (const CompiledBoundary& cb : bcs_) {
        const BoundaryConfig& bc = cb.config;
        if (bc.type != BoundaryType::Fixed && bc.type != BoundaryType::Velocity)
            continue;
        bool active = true;
        Vec3 value{};
        if (bc.type == BoundaryType::Velocity) {
            if (t_half < bc.start) {
                active = true; // before start the boundary holds still
            } else if (t_half < bc.end) {
                value = bc.velocity;
            } else {
                active = bc.after == AfterEnd::Hold;
            }
        }
        if (!active)
            continue;
        for (std::int32_t i : cb.particles) {
            for (int c = 0; c < 3; ++c) {
                if (bc.components[c])
                    particles_.v[i][c] = value[c];
            }
        }
    }
}

void Simulation::integrate(bool record) {
    ScopedTimer t(timers_.integrate);
    const std::size_t n = particles_.n_owned;
    const double dt = dt_info_.dt;
    if (!record) {
        // One pass over the particles no boundary prescribes (eqs. 2 and 3 back to back, the
        // same operations as below); the prescribed ones get eq. 2, their prescription, eq. 3.
        const std::uint8_t* const prescribed = prescribed_.data();
        if (particles_.mass.is_uniform()) {
            const double dt_m = dt / particles_.mass.uniform; // (the same bits as per particle)
#pragma omp parallel for schedule(static) if (threaded_)
            for (std::size_t i = 0; i < n; ++i) {
                if (prescribed[i])
                    continue;
                particles_.v[i] += dt_m * particles_.f[i];
                particles_.u[i] += dt * particles_.v[i];
            }
        } else {
#pragma omp parallel for schedule(static) if (threaded_)
            for (std::size_t i = 0; i < n; ++i) {
                if (prescribed[i])
                    continue;
                particles_.v[i] += (dt / particles_.mass[i]) * particles_.f[i];
                particles_.u[i] += dt * particles_.v[i];
            }
        }
        for (std::int32_t i : prescribed_list_)
            particles_.v[i] += (dt / particles_.mass[i]) * particles_.f[i];
        prescribe_velocities((double(step_) + 0.5) * dt);
        for (std::int32_t i : prescribed_list_)
            particles_.u[i] += dt * particles_.v[i];
        return;
    }
    // Recording: the kinetic energy at t_n is ½ m v^{n−½}·v^{n+½} (with it, kinetic + strain
    // energy is exactly conserved by the leapfrog scheme for a linear conservative system), and
    // a probe's velocity at t_n the mean of the two. v^{n−½} is kept only where v^{n+½} is not
    // final after the kick (the prescribed particles) and for the probes' particles.
    std::vector<Vec3> v_prescribed(prescribed_list_.size()), v_probe;
    for (std::size_t k = 0; k < prescribed_list_.size(); ++k)
        v_prescribed[k] = particles_.v[std::size_t(prescribed_list_[k])];
    for (const auto& owners : probe_owner_) {
        for (std::int32_t i : owners)
            v_probe.push_back(particles_.v[std::size_t(i)]);
    }
    // Eq. 2: v^{n+½} = v^{n−½} + ΣF^n / m Δt.
    const std::uint8_t* const prescribed = prescribed_.data();
#pragma omp parallel for schedule(static) if (threaded_)
    for (std::size_t i = 0; i < n; ++i) {
        const Vec3 before = particles_.v[i];
        particles_.v[i] += (dt / particles_.mass[i]) * particles_.f[i];
        if (!prescribed[i])
            thread_sums().kinetic.add(0.5 * particles_.mass[i] * dot(before, particles_.v[i]));
    }
    prescribe_velocities((double(step_) + 0.5) * dt);
    for (std::size_t k = 0; k < prescribed_list_.size(); ++k) {
        const std::size_t i = std::size_t(prescribed_list_[k]);
        rec_sums_[0].kinetic.add(0.5 * particles_.mass[i] * dot(v_prescribed[k], particles_.v[i]));
    }
    // Probes at t_n: u^n and the mean of v^{n−½} and v^{n+½} (owner rank only; others 0).
    rec_probe_.assign(6 * probe_owner_.size(), 0.0);
    std::size_t at = 0;
    for (std::size_t q = 0; q < probe_owner_.size(); ++q) {
        for (std::int32_t i : probe_owner_[q]) {
            const Vec3& before = v_probe[at++];
            for (int c = 0; c < 3; ++c) {
                rec_probe_[6 * q + c] = particles_.u[i][c];
                rec_probe_[6 * q + 3 + c] = 0.5 * (before[c] + particles_.v[i][c]);
            }
        }
    }
    // Eq. 3: u^{n+1} = u^n + v^{n+½} Δt.
#pragma omp parallel for schedule(static) if (threaded_)
    for (std::size_t i = 0; i < n; ++i)
        particles_.u[i] += dt * particles_.v[i];
}

void Simulation::commit_breaks() {
    ScopedTimer t(timers_.breaks);
    // Only bond_pass marks bonds kBrokenNow, and it flags that it did: a step without a new
    // break skips the scan of every bond state.
    if (!breaks_pending_)
        return;
    breaks_pending_ = false;
    const std::size_t n = particles_.n_owned;
    std::int64_t newly = 0;
    lsq_dirty_.resize(n, 0);
    std::uint8_t* const dirty = lsq_dirty_.data();
#pragma omp parallel for schedule(static) reduction(+ : newly) if (threaded_)
    for (std::size_t i = 0; i < n; ++i) {
        for (std::uint32_t k = bonds_.offset[i]; k < bonds_.offset[i + 1]; ++k) {
            if (bonds_.state[k] == kBrokenNow) {
                bonds_.state[k] = kBroken;
                dirty[i] = 1;
                ++newly;
            }
        }
    }
    // The least-squares sets of the particles that lost bonds, serially (shared A⁻¹ table);
    // an A⁻¹ made anisotropic gets its particle a slot for W's skew part.
    for (std::size_t i = 0; i < n; ++i) {
        if (!dirty[i])
            continue;
        dirty[i] = 0;
        update_lsq(i);
        if (!sc_class_.empty() && sc_class_[i] >= sc::kRegular) {
            // No longer all intact: a masked vector lane at the same offsets (its broken bonds
            // as absent ones, or contacts), while its A⁻¹ stays valid; else the scalar kernel.
            sc_class_[i] = sc::masked_class(sc_class_[i], particles_.lsq_ok(i));
            std::uint32_t live = 0, slot = bonds_.offset[i];
            for (std::uint32_t m = bonds_.lattice.mask[i]; m != 0; m &= m - 1, ++slot)
                live |= std::uint32_t(bonds_.state[slot] == kIntact) << std::countr_zero(m);
            if (sc_live_.empty())
                sc_live_.assign(bonds_.lattice.mask.begin(), bonds_.lattice.mask.end());
            sc_live_[i] = live;
        }
        sc_plan_lanes_.fill(-1); // a class or an A⁻¹ changed: the plans are rebuilt
        if (particles_.uses_shear_w)
            hold_skew(i);
    }
    if (skew_renumber_) {
        particles_.shear_w.renumber();
        skew_renumber_ = false;
    }
    broken_local_ += newly;
}

// -------------------------------------------------------------------------------------------
// Diagnostics

std::int64_t Simulation::broken_bonds() {
    return comm_.sum_of(broken_local_) / 2;
}

double Simulation::kinetic_energy_half_step() {
    return reproducible_sums_of(comm_, 1, particles_.n_owned, [&](std::size_t, std::size_t i) {
        return 0.5 * particles_.mass[i] * dot(particles_.v[i], particles_.v[i]);
    })[0];
}

std::vector<std::string> Simulation::history_columns() const {
    std::vector<std::string> cols{"kinetic_energy", "strain_energy", "total_energy",
                                  "broken_bonds"};
    for (const CompiledBoundary& cb : bcs_) {
        const std::string& nm = cb.config.name;
        for (const char* s : {"_fx", "_fy", "_fz", "_ux", "_uy", "_uz"})
            cols.push_back(nm + s);
        if (cb.config.area)
            cols.push_back(nm + "_stress");
        if (cb.config.gauge_length)
            cols.push_back(nm + "_strain");
    }
    for (const ProbeConfig& pr : config_.output.probes) {
        for (const char* s : {"_ux", "_uy", "_uz", "_vx", "_vy", "_vz"})
            cols.push_back(pr.name + s);
    }
    return cols;
}

HistoryRow Simulation::history_row() {
    if (!have_record_)
        throw Error(ErrorCode::Internal, "history_row() before a recorded step");
    // The energies: the threads' exact sums, merged; the boundary and probe columns (few
    // terms) as copies.
    std::array<ExactSum, 2> energies;
    for (ThreadSums& t : rec_sums_) {
        energies[0].merge(t.kinetic);
        energies[1].merge(t.strain);
    }
    const std::vector<double> esum = exact_sums(comm_, energies);
    std::vector<std::vector<double>> small;
    for (std::size_t b = 0; b < bcs_.size(); ++b) {
        for (int c = 0; c < 3; ++c) {
            std::vector<double> col;
            for (std::size_t k = 0; k < bcs_[b].particles.size(); ++k) {
                col.push_back(rec_reaction_[b][3 * k + c]);
            }
            small.push_back(std::move(col));
        }
        for (int c = 0; c < 3; ++c) {
            std::vector<double> col;
            for (std::size_t k = 0; k < bcs_[b].particles.size(); ++k) {
                col.push_back(rec_mean_u_[b][3 * k + c]);
            }
            small.push_back(std::move(col));
        }
    }
    for (double value : rec_probe_)
        small.push_back({value});
    const auto sums = reproducible_sums(comm_, small);
    HistoryRow row;
    row.step = record_step_;
    row.time = double(record_step_) * dt_info_.dt;
    std::size_t at = 0;
    const double ke = esum[0];
    const double se = esum[1];
    row.values = {ke, se, ke + se, double(broken_bonds())};
    for (const CompiledBoundary& cb : bcs_) {
        Vec3 f{sums[at], sums[at + 1], sums[at + 2]};
        Vec3 u{sums[at + 3], sums[at + 4], sums[at + 5]};
        at += 6;
        for (int c = 0; c < 3; ++c)
            row.values.push_back(f[c]);
        for (int c = 0; c < 3; ++c)
            row.values.push_back(u[c]);
        if (cb.config.area)
            row.values.push_back(dot(f, cb.direction) / *cb.config.area);
        if (cb.config.gauge_length) {
            row.values.push_back(dot(u, cb.direction) / *cb.config.gauge_length);
        }
    }
    for (std::size_t q = 0; q < probe_owner_.size(); ++q) {
        for (int c = 0; c < 6; ++c)
            row.values.push_back(sums[at++]);
    }
    return row;
}

Sym6 Simulation::virial_stress(double volume) {
    measure_virial_ = true;
    compute_forces(false, true);
    measure_virial_ = false;
    std::vector<std::vector<double>> cols(6, std::vector<double>(particles_.n_owned));
    for (std::size_t i = 0; i < particles_.n_owned; ++i) {
        const Sym6 s = sym_part(virial_[i]);
        for (int c = 0; c < 6; ++c)
            cols[c][i] = s[c];
    }
    const auto sums = reproducible_sums(comm_, cols);
    Sym6 out;
    for (int c = 0; c < 6; ++c)
        out[c] = sums[c] / volume;
    return out;
}

std::vector<Sym6> Simulation::particle_stress() {
    measure_virial_ = true;
    compute_forces(false, true);
    measure_virial_ = false;
    std::vector<Sym6> out(particles_.n_owned);
    for (std::size_t i = 0; i < particles_.n_owned; ++i)
        out[i] = scaled(1.0 / particles_.volume[i], sym_part(virial_[i]));
    return out;
}

void Simulation::apply_stiffness(const std::vector<Vec3>& x, std::vector<Vec3>& out) {
    const std::size_t n = particles_.n_owned;
    std::vector<Vec3> saved(particles_.u.begin(),
                            particles_.u.begin() + static_cast<std::ptrdiff_t>(n));
    std::copy(x.begin(), x.begin() + static_cast<std::ptrdiff_t>(n), particles_.u.begin());
    compute_forces(false, true);
    out.resize(n);
    for (std::size_t i = 0; i < n; ++i)
        out[i] = -1.0 * particles_.f[i];
    std::copy(saved.begin(), saved.end(), particles_.u.begin());
}

} // namespace dlsm::physics
