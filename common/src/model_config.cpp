// STUB: being implemented (parser, validator, to_json). Only the enum names are real.
#include "dlsm/common/model_config.hpp"

#include <stdexcept>

namespace dlsm {

const char* to_string(LatticeType type) {
    switch (type) {
    case LatticeType::SC18: return "sc18";
    case LatticeType::FCC12: return "fcc12";
    case LatticeType::Random: return "random";
    }
    return "?";
}
const char* to_string(LawType type) {
    switch (type) {
    case LawType::Elastic: return "elastic";
    case LawType::Brittle: return "brittle";
    case LawType::Bilinear: return "bilinear";
    case LawType::Trilinear: return "trilinear";
    case LawType::Nonlinear: return "nonlinear";
    }
    return "?";
}
const char* to_string(RegionShape shape) {
    switch (shape) {
    case RegionShape::All: return "all";
    case RegionShape::Box: return "box";
    case RegionShape::Cylinder: return "cylinder";
    case RegionShape::Sphere: return "sphere";
    case RegionShape::Face: return "face";
    }
    return "?";
}
const char* to_string(BoundaryType type) {
    switch (type) {
    case BoundaryType::Fixed: return "fixed";
    case BoundaryType::Velocity: return "velocity";
    case BoundaryType::Pressure: return "pressure";
    case BoundaryType::Viscous: return "viscous";
    }
    return "?";
}
const char* to_string(ShearForm form) {
    switch (form) {
    case ShearForm::Energy: return "energy";
    case ShearForm::Pairwise: return "pairwise";
    }
    return "?";
}
const char* to_string(DampingType type) {
    switch (type) {
    case DampingType::None: return "none";
    case DampingType::Local: return "local";
    case DampingType::Viscous: return "viscous";
    }
    return "?";
}
const char* to_string(Field field) {
    switch (field) {
    case Field::Displacement: return "displacement";
    case Field::Velocity: return "velocity";
    case Field::Strain: return "strain";
    case Field::Damage: return "damage";
    }
    return "?";
}

} // namespace dlsm
