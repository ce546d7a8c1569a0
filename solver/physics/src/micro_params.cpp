#include "dlsm/physics/micro_params.hpp"

#include <cmath>
#include <sstream>

#include "dlsm/base/error.hpp"
#include "dlsm/model/lattice.hpp"

namespace dlsm::physics {

double lattice_alpha(const LatticeConfig& lattice, double measured) {
    if (lattice.type == LatticeType::Random) {
        if (!(measured > 0)) {
            throw Error(ErrorCode::Internal, "random packing without a measured alpha");
        }
        return measured;
    }
    const BulkCell cell = bulk_cell(lattice.type, lattice.spacing);
    return cell.sum_l2 / cell.volume;
}

SpringStiffness spring_stiffness(double e, double nu, double alpha) {
    return {3.0 * e / (alpha * (1.0 - 2.0 * nu)),
            3.0 * e * (1.0 - 4.0 * nu) / (alpha * (1.0 + nu) * (1.0 - 2.0 * nu))};
}

namespace {

// The secant f̃(α)/α must not increase with α, or damage D = max(D, D(α)) would leave the law's
// curve on monotonic loading. Checked on a fine grid.
void check_monotone(const DamageLaw& law, const std::string& where) {
    if (law.type == LawType::Elastic)
        return;
    const DamageEvaluator ev(law);
    double prev = 0;
    for (int k = 1; k < 2000; ++k) {
        const double u = law.u_ult * k / 2000.0;
        const double d = ev.damage(u);
        if (d < prev - 1e-12) {
            std::ostringstream msg;
            msg << "the " << to_string(law.type) << " law with delta1 = " << law.delta1
                << ", delta2 = " << law.delta2 << ", k_red = " << law.k_red
                << ", beta = " << law.beta
                << " has a damage that decreases at u/u_ult = " << double(k) / 2000.0
                << " (its secant stiffness rises): damage must never decrease; lower k_red "
                   "or beta, or widen delta2 - delta1";
            throw ConfigError(where, msg.str());
        }
        prev = d;
    }
}

} // namespace

std::vector<BondParams> derive_bond_params(const ModelConfig& config, double alpha) {
    std::vector<BondParams> out;
    for (std::size_t m = 0; m < config.materials.size(); ++m) {
        const auto& mat = config.materials[m];
        const std::string path = "materials[" + std::to_string(m) + "]";
        check_monotone(mat.normal, path + ".law");
        if (mat.shear)
            check_monotone(*mat.shear, path + ".shear_law");
        BondParams p;
        const auto k = spring_stiffness(mat.youngs_modulus, mat.poisson_ratio, alpha);
        p.kn = k.kn;
        p.ks = k.ks;
        p.normal = DamageEvaluator(mat.normal);
        p.has_shear_law = mat.shear.has_value();
        if (mat.shear)
            p.shear = DamageEvaluator(*mat.shear);
        p.friction = mat.friction;
        out.push_back(p);
    }
    return out;
}

double p_wave_speed(const MaterialConfig& m) {
    const double e = m.youngs_modulus, nu = m.poisson_ratio;
    return std::sqrt(e * (1 - nu) / ((1 + nu) * (1 - 2 * nu) * m.density));
}

double s_wave_speed(const MaterialConfig& m) {
    return std::sqrt(m.youngs_modulus / (2 * (1 + m.poisson_ratio) * m.density));
}

} // namespace dlsm::physics
