#pragma once
// Micro-constitutive laws of the springs (seed paper eqs. 7–11), as small evaluators:
// parameters in, damage out. No state: the bond stores its damage D and the caller keeps
// D = max(D, damage(α)) so that damage never decreases.
//
// α = u/u* is the spring deformation over its ultimate deformation. The force is
// f = (1 − D) k0 u (eq. 8). With f̃ = f/(k0 u*) (docs/PHYSICS.md, "Damage laws"):
//   trilinear (eq. 10):  f̃ = α                                   α ≤ δ1
//                        f̃ = δ1 + (K δ2 − δ1)(α − δ1)/(δ2 − δ1)  δ1 < α ≤ δ2
//                        f̃ = K δ2 (1 − α)/(1 − δ2)               δ2 < α < 1
//   brittle = trilinear with δ1 = δ2 = 1, K = 0; bilinear = δ2 = 1, K = 0;
//   nonlinear (eq. 11, the reading continuous at δ1 and δ2), d = (α − δ1)/(δ2 − δ1):
//                        f̃ = α                                   α ≤ δ1
//                        f̃ = δ1 + β (K δ2 − δ1) d e^(1−d)         δ1 < α ≤ δ2
//                        f̃ = (1 − β) δ1 + β K δ2 (1 − α)/(1 − δ2) δ2 < α < 1
//   and D = 1 − f̃/α; every law is broken (D = 1) for α ≥ 1.

#include <cmath>

#include "dlsm/model/model_config.hpp"

namespace dlsm::physics {

class DamageEvaluator {
public:
    DamageEvaluator() = default;
    explicit DamageEvaluator(const DamageLaw& law)
        : type_(law.type), inv_u_ult_(law.type == LawType::Elastic ? 0.0 : 1.0 / law.u_ult),
          d1_(law.delta1), d2_(law.delta2), k_(law.k_red), beta_(law.beta) {}

    bool can_break() const { return type_ != LawType::Elastic; }
    // Whether damage() takes values strictly between 0 and 1 (softening laws). Elastic and
    // brittle springs are intact with D = 0 or broken: their D need not be stored.
    bool softens() const { return type_ != LawType::Elastic && type_ != LawType::Brittle; }
    double u_ult() const { return can_break() ? 1.0 / inv_u_ult_ : 0.0; }
    // 1/u* (1/m; 0 for elastic): damage() breaks a brittle spring at u · (1/u*) ≥ 1.
    double inv_u_ult() const { return inv_u_ult_; }
    bool brittle() const { return type_ == LawType::Brittle; }

    // Normalised force f̃(α) for α ≥ 0 (monotonic loading curve).
    double force_ratio(double alpha) const {
        if (type_ == LawType::Elastic)
            return alpha;
        if (alpha >= 1.0)
            return 0.0;
        if (alpha <= d1_)
            return alpha;
        switch (type_) {
        case LawType::Brittle:
            return alpha;
        case LawType::Bilinear:
            return d1_ * (1.0 - alpha) / (1.0 - d1_);
        case LawType::Trilinear:
            if (alpha <= d2_)
                return d1_ + (k_ * d2_ - d1_) * (alpha - d1_) / (d2_ - d1_);
            return k_ * d2_ * (1.0 - alpha) / (1.0 - d2_);
        case LawType::Nonlinear: {
            if (alpha <= d2_) {
                const double d = (alpha - d1_) / (d2_ - d1_);
                return d1_ + beta_ * (k_ * d2_ - d1_) * d * std::exp(1.0 - d);
            }
            return (1.0 - beta_) * d1_ + beta_ * k_ * d2_ * (1.0 - alpha) / (1.0 - d2_);
        }
        case LawType::Elastic:
            break;
        }
        return alpha;
    }

    // Damage D(u) in [0, 1] for a deformation u ≥ 0 (m); 1 means broken.
    double damage(double u) const {
        if (type_ == LawType::Elastic || !(u > 0))
            return 0.0;
        const double alpha = u * inv_u_ult_;
        if (alpha >= 1.0)
            return 1.0;
        if (alpha <= d1_)
            return 0.0;
        const double d = 1.0 - force_ratio(alpha) / alpha;
        return d < 0 ? 0.0 : (d > 1 ? 1.0 : d);
    }

private:
    LawType type_ = LawType::Elastic;
    double inv_u_ult_ = 0;
    double d1_ = 1, d2_ = 1, k_ = 0, beta_ = 0.3;
};

} // namespace dlsm::physics
