// Region membership by reference position (model_data.hpp).
#include <algorithm>
#include <cmath>
#include <limits>

#include "dlsm/model/model_data.hpp"

namespace dlsm {

Bounds bounds_of(const ParticleSet& particles) {
    Bounds b;
    if (particles.size() == 0)
        return b;
    b.min = b.max = particles.position[0];
    for (const Vec3& x : particles.position) {
        for (int k = 0; k < 3; ++k) {
            b.min[k] = std::min(b.min[k], x[k]);
            b.max[k] = std::max(b.max[k], x[k]);
        }
    }
    return b;
}

bool region_contains(const Region& region, const Vec3& x, const Bounds& bounds, double spacing) {
    const double tol = 1e-9 * spacing;
    switch (region.shape) {
    case RegionShape::All:
        return true;
    case RegionShape::Box:
        for (int k = 0; k < 3; ++k) {
            if (x[k] < region.min[k] - tol || x[k] > region.max[k] + tol)
                return false;
        }
        return true;
    case RegionShape::Cylinder: {
        const int a = region.axis;
        if (x[a] < region.axis_min - tol || x[a] > region.axis_max + tol)
            return false;
        double r2 = 0;
        for (int k = 0; k < 3; ++k) {
            if (k == a)
                continue;
            const double d = x[k] - region.center[k];
            r2 += d * d;
        }
        const double r = region.radius + tol;
        return r2 <= r * r;
    }
    case RegionShape::Sphere: {
        double r2 = 0;
        for (int k = 0; k < 3; ++k) {
            const double d = x[k] - region.center[k];
            r2 += d * d;
        }
        const double r = region.radius + tol;
        return r2 <= r * r;
    }
    case RegionShape::Face: {
        const int a = region.axis;
        const double depth = region.depth.value_or(0.5 * spacing);
        if (region.side < 0)
            return x[a] <= bounds.min[a] + depth + tol;
        return x[a] >= bounds.max[a] - depth - tol;
    }
    }
    return false;
}

} // namespace dlsm
