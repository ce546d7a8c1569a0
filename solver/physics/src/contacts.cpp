// Contacts between particles that were never bonded (Simulation step 6): a cell list over the
// current positions of owned and ghost particles, rebuilt when any particle has moved more than
// half the search margin since the last search (a global, exact max: the same decision on every
// rank and layout) or every contact_interval steps.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <tuple>
#include <unordered_map>

#include "dlsm/physics/simulation.hpp"

namespace dlsm::physics {

namespace {

struct CellKey {
    std::int64_t x, y, z;
    bool operator==(const CellKey& o) const { return x == o.x && y == o.y && z == o.z; }
};
struct CellHash {
    std::size_t operator()(const CellKey& k) const {
        return std::size_t(k.x * 73856093) ^ std::size_t(k.y * 19349663) ^
               std::size_t(k.z * 83492791);
    }
};

auto contact_key(std::int64_t gid, const Image& img) {
    return std::make_tuple(gid, img[0], img[1], img[2]);
}

} // namespace

void Simulation::search_contacts() {
    const std::size_t n = particles_.n_owned;
    const std::size_t total = particles_.size();
    double max_r = 0;
    max_r = std::max(max_r, particles_.radius.max());
    const double reach = 2.0 * max_r + contact_skin_;
    const double cell = reach;
    std::vector<Vec3> x(total);
    for (std::size_t i = 0; i < total; ++i)
        x[i] = particles_.x0[i] + particles_.u[i];
    std::unordered_map<CellKey, std::vector<std::int32_t>, CellHash> grid;
    grid.reserve(total);
    auto key_of = [&](const Vec3& xi) {
        return CellKey{std::int64_t(std::floor(xi[0] / cell)),
                       std::int64_t(std::floor(xi[1] / cell)),
                       std::int64_t(std::floor(xi[2] / cell))};
    };
    for (std::size_t i = 0; i < total; ++i)
        grid[key_of(x[i])].push_back(std::int32_t(i));

    Contacts next;
    next.offset.assign(n + 1, 0);
    std::vector<std::vector<std::int32_t>> found(n);
#pragma omp parallel for schedule(dynamic, 256) if (threaded_)
    for (std::size_t i = 0; i < n; ++i) {
        const CellKey c = key_of(x[i]);
        for (std::int64_t dz = -1; dz <= 1; ++dz) {
            for (std::int64_t dy = -1; dy <= 1; ++dy) {
                for (std::int64_t dx = -1; dx <= 1; ++dx) {
                    const auto it = grid.find(CellKey{c.x + dx, c.y + dy, c.z + dz});
                    if (it == grid.end())
                        continue;
                    for (std::int32_t j : it->second) {
                        if (std::size_t(j) == i)
                            continue;
                        const Vec3 dd = x[j] - x[i];
                        const double lim =
                            particles_.radius[i] + particles_.radius[j] + contact_skin_;
                        if (dot(dd, dd) >= lim * lim)
                            continue;
                        bool bonded = false;
                        Bonds::RowScratch scratch;
                        const Bonds::Row r = bonds_.row(i, scratch);
                        for (std::uint32_t k = 0; k < bonds_.offset[i + 1] - bonds_.offset[i];
                             ++k) {
                            if (r.partner[k] == j) {
                                bonded = true;
                                break;
                            }
                        }
                        if (!bonded)
                            found[i].push_back(j);
                    }
                }
            }
        }
        // Fixed summation order: by partner global id, then image.
        std::sort(found[i].begin(), found[i].end(), [&](std::int32_t a, std::int32_t b) {
            return contact_key(particles_.gid[a], particles_.image[a]) <
                   contact_key(particles_.gid[b], particles_.image[b]);
        });
    }
    for (std::size_t i = 0; i < n; ++i) {
        next.offset[i + 1] = next.offset[i] + std::uint32_t(found[i].size());
        for (std::int32_t j : found[i]) {
            next.partner.push_back(j);
            next.partner_gid.push_back(particles_.gid[j]);
            next.partner_image.push_back(particles_.image[j]);
        }
    }
    // Carry the tangential springs of contacts that persist (both lists are sorted per owner).
    next.slip.assign(next.size(), Vec3{});
    if (!contacts_.slip.empty() && contacts_.offset.size() == n + 1) {
        for (std::size_t i = 0; i < n; ++i) {
            std::uint32_t a = contacts_.offset[i], b = next.offset[i];
            while (a < contacts_.offset[i + 1] && b < next.offset[i + 1]) {
                const auto ka = contact_key(contacts_.partner_gid[a], contacts_.partner_image[a]);
                const auto kb = contact_key(next.partner_gid[b], next.partner_image[b]);
                if (ka < kb) {
                    ++a;
                } else if (kb < ka) {
                    ++b;
                } else {
                    next.slip[b++] = contacts_.slip[a++];
                }
            }
        }
    }
    next.u_at_build.assign(particles_.u.begin(), particles_.u.begin() + std::ptrdiff_t(n));
    next.built_step = step_;
    contacts_ = std::move(next);
}

void Simulation::contact_pass(bool record) {

    const auto t0 = std::chrono::steady_clock::now();
    const std::size_t n = particles_.n_owned;
    if (contact_skin_ == 0)
        contact_skin_ = 0.25 * spacing_;
    // 6a. Rebuild decision, identical on every rank.
    double moved = 0;
    if (contacts_.built_step >= 0) {
        for (std::size_t i = 0; i < n; ++i) {
            const Vec3 d = particles_.u[i] - contacts_.u_at_build[i];
            moved = std::max(moved, dot(d, d));
        }
    }
    moved = comm_.max_of(moved);
    const bool due =
        contacts_.built_step < 0 || step_ - contacts_.built_step >= config_.solver.contact_interval;
    if (due || std::sqrt(moved) > 0.5 * contact_skin_)
        search_contacts();

    // 6b. Forces: compression-only normal spring on the overlap, optional Coulomb friction.
    const double dt = dt_info_.dt;
    const bool friction = std::any_of(bonds_.params.begin(), bonds_.params.end(),
                                      [](const BondParams& bp) { return bp.friction > 0; });
#pragma omp parallel for schedule(static) if (threaded_)
    for (std::size_t i = 0; i < n; ++i) {
        Vec3 force{};
        double energy = 0;
        const Vec3 xi = particles_.x0[i] + particles_.u[i];
        for (std::uint32_t k = contacts_.offset[i]; k < contacts_.offset[i + 1]; ++k) {
            const std::int32_t j = contacts_.partner[k];
            const Vec3 dd = (particles_.x0[j] + particles_.u[j]) - xi;
            const double dist = norm(dd);
            const double overlap = particles_.radius[i] + particles_.radius[j] - dist;
            if (!(overlap > 0) || !(dist > 0)) {
                contacts_.slip[k] = Vec3{};
                continue;
            }
            const Vec3 nrm = (1.0 / dist) * dd;
            const BondParams& pa = bonds_.params[particles_.material[i]];
            const BondParams& pb = bonds_.params[particles_.material[j]];
            const double kc = 2.0 * pa.kn * pb.kn / (pa.kn + pb.kn);
            const double fn = kc * overlap;
            Vec3 fk = (-fn) * nrm; // pushes i away from j
            const double mu = 0.5 * (pa.friction + pb.friction);
            if (friction && mu > 0) {
                const Vec3 dv = particles_.v[j] - particles_.v[i];
                const Vec3 dvt = dv - dot(dv, nrm) * nrm;
                Vec3 s = contacts_.slip[k];
                s = s - dot(s, nrm) * nrm;
                s += dt * dvt;
                Vec3 ft = kc * s;
                const double cap = mu * fn;
                const double ftn = norm(ft);
                if (ftn > cap && ftn > 0) {
                    ft = (cap / ftn) * ft;
                    s = (1.0 / kc) * ft;
                }
                contacts_.slip[k] = s;
                fk += ft;
            }
            force += fk;
            if (record)
                energy += 0.5 * 0.5 * fn * overlap;
        }
        particles_.f[i] += force;
        if (record)
            thread_sums().strain.add(energy);
    }
    timers_.contacts +=
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

} // namespace dlsm::physics
