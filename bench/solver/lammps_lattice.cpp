// Writes a LAMMPS data file (atom_style bond) of the simple-cubic 18-neighbour lattice that
// `dlsm model box --cells NX NY NZ` builds: NX×NY×NZ particles at spacing A (m), each bonded to
// its 6 face neighbours (bond type 1, length A) and 12 edge-diagonal neighbours (bond type 2,
// length A√2), every bond stored once (i < j in the +x/+y/+z half-space), free surfaces.
//   lammps_lattice NX NY NZ A OUT.data
#include <cstdio>
#include <cstdlib>
#include <vector>

int main(int argc, char** argv) {
    if (argc != 6) {
        std::fprintf(stderr, "usage: lammps_lattice NX NY NZ SPACING OUT.data\n");
        return 2;
    }
    const long nx = std::atol(argv[1]), ny = std::atol(argv[2]), nz = std::atol(argv[3]);
    const double a = std::atof(argv[4]);
    std::FILE* f = std::fopen(argv[5], "w");
    if (!f || nx < 2 || ny < 2 || nz < 2 || !(a > 0))
        return 2;
    auto id = [&](long i, long j, long k) { return 1 + i + nx * (j + ny * k); };
    // Half of the 18 neighbours: 3 face + 6 edge-diagonal offsets, each bond once.
    const int off[9][3] = {{1, 0, 0}, {0, 1, 0},  {0, 0, 1}, {1, 1, 0}, {1, -1, 0},
                           {1, 0, 1}, {1, 0, -1}, {0, 1, 1}, {0, 1, -1}};
    long nbonds = 0;
    for (long k = 0; k < nz; ++k)
        for (long j = 0; j < ny; ++j)
            for (long i = 0; i < nx; ++i)
                for (const auto& o : off) {
                    const long p = i + o[0], q = j + o[1], r = k + o[2];
                    if (p >= 0 && p < nx && q >= 0 && q < ny && r >= 0 && r < nz)
                        ++nbonds;
                }
    const double m = 2700.0 * a * a * a; // kg: ρ a³
    std::fprintf(f, "DLSM bench SC-18 lattice %ldx%ldx%ld spacing %g m\n\n", nx, ny, nz, a);
    std::fprintf(f, "%ld atoms\n%ld bonds\n1 atom types\n2 bond types\n\n", nx * ny * nz, nbonds);
    std::fprintf(f, "%.9g %.9g xlo xhi\n%.9g %.9g ylo yhi\n%.9g %.9g zlo zhi\n\n", -a, nx * a, -a,
                 ny * a, -a, nz * a);
    std::fprintf(f, "Masses\n\n1 %.9g\n\nAtoms # bond\n\n", m);
    for (long k = 0; k < nz; ++k)
        for (long j = 0; j < ny; ++j)
            for (long i = 0; i < nx; ++i)
                std::fprintf(f, "%ld 1 1 %.9g %.9g %.9g\n", id(i, j, k), i * a, j * a, k * a);
    std::fprintf(f, "\nBonds\n\n");
    long b = 0;
    for (long k = 0; k < nz; ++k)
        for (long j = 0; j < ny; ++j)
            for (long i = 0; i < nx; ++i)
                for (int t = 0; t < 9; ++t) {
                    const long p = i + off[t][0], q = j + off[t][1], r = k + off[t][2];
                    if (p >= 0 && p < nx && q >= 0 && q < ny && r >= 0 && r < nz)
                        std::fprintf(f, "%ld %d %ld %ld\n", ++b, t < 3 ? 1 : 2, id(i, j, k),
                                     id(p, q, r));
                }
    return std::fclose(f) == 0 ? 0 : 1;
}
