"""Checks a merged results.xdmf with ParaView's own XDMF readers.

Usage (run by ctest):
    pvpython --force-offscreen-rendering check_xdmf.py XDMF POINTS ARRAYS TIMES

XDMF    absolute path of the merged results.xdmf (a bare relative name makes ParaView's
        readers join the HDF5 file name wrongly)
POINTS  expected number of points (particles) of every time step
ARRAYS  comma-separated expected point-data array names (exactly these)
TIMES   comma-separated expected time values (s), in order

Every reader ParaView offers for .xdmf files (XDMFReader = XDMF 2, Xdmf3ReaderS and
Xdmf3ReaderT = XDMF 3) must read the file with POINTS points and as many vertex cells (so
that the particles render), exactly the ARRAYS, the TIMES as time steps, and fields that
change from the first time step to the last. Exits 1 with a message on the first failure.
"""

import math
import sys

from paraview import servermanager
import paraview.simple as pvs

VECTOR_ARRAYS = {"displacement": (3,), "velocity": (3,)}
# XDMF Tensor6: the XDMF 2 reader expands it to the 9 components of the full tensor, the
# XDMF 3 readers keep its 6.
TENSOR_ARRAYS = {"strain": (6, 9)}


def fail(message):
    print("check_xdmf: FAIL: " + message, file=sys.stderr)
    sys.exit(1)


def first_leaf(data):
    """The first non-composite dataset of `data` (readers may wrap the grid in blocks)."""
    if data is None:
        return None
    if data.IsA("vtkMultiBlockDataSet"):
        for k in range(data.GetNumberOfBlocks()):
            leaf = first_leaf(data.GetBlock(k))
            if leaf is not None:
                return leaf
        return None
    return data


def array_range(data, name):
    array = data.GetPointData().GetArray(name)
    return [array.GetRange(c) for c in range(array.GetNumberOfComponents())]


def check_reader(reader_name, path, points, arrays, times):
    constructor = getattr(pvs, reader_name, None)
    if constructor is None:
        fail("this ParaView has no reader %s" % reader_name)
    if reader_name == "XDMFReader":
        reader = constructor(FileNames=[path])
    else:
        reader = constructor(FileName=[path])
    found_times = list(reader.TimestepValues or [])
    if len(found_times) != len(times) or any(
            abs(a - b) > 1e-12 * max(1.0, abs(b)) for a, b in zip(found_times, times)):
        fail("%s: time steps %s, expected %s" % (reader_name, found_times, times))
    ranges = []
    for t in times:
        reader.UpdatePipeline(t)
        data = first_leaf(servermanager.Fetch(reader))
        if data is None:
            fail("%s: no data at t = %r" % (reader_name, t))
        if data.GetNumberOfPoints() != points:
            fail("%s: %d points at t = %r, expected %d"
                 % (reader_name, data.GetNumberOfPoints(), t, points))
        if data.GetNumberOfCells() != points:
            fail("%s: %d cells at t = %r, expected %d vertex cells"
                 % (reader_name, data.GetNumberOfCells(), t, points))
        point_data = data.GetPointData()
        names = sorted(point_data.GetArrayName(k) for k in range(point_data.GetNumberOfArrays()))
        if names != sorted(arrays):
            fail("%s: point arrays %s at t = %r, expected %s"
                 % (reader_name, names, t, sorted(arrays)))
        for name in arrays:
            components = point_data.GetArray(name).GetNumberOfComponents()
            allowed = VECTOR_ARRAYS.get(name) or TENSOR_ARRAYS.get(name) or (1,)
            if components not in allowed:
                fail("%s: array %s has %d components, expected %s"
                     % (reader_name, name, components, " or ".join(map(str, allowed))))
        ranges.append({name: array_range(data, name) for name in arrays})
    if len(times) > 1:
        for name in ("displacement", "velocity", "strain"):
            if name in arrays and ranges[0][name] == ranges[-1][name]:
                fail("%s: array %s is the same at t = %r and t = %r: the grids do not point at "
                     "their own frames" % (reader_name, name, times[0], times[-1]))
    pvs.Delete(reader)
    print("check_xdmf: %s: %d points, arrays %s, times %s: ok"
          % (reader_name, points, ",".join(sorted(arrays)), found_times))


def main(argv):
    if len(argv) != 5:
        fail("usage: check_xdmf.py XDMF POINTS ARRAYS TIMES")
    path, points, arrays, times = argv[1], int(argv[2]), argv[3].split(","), argv[4].split(",")
    if not path.startswith("/"):
        fail("give the XDMF file's absolute path, not %r" % path)
    times = [float(t) for t in times if t != ""]
    if any(not math.isfinite(t) for t in times):
        fail("times must be finite")
    for reader_name in ("XDMFReader", "Xdmf3ReaderS", "Xdmf3ReaderT"):
        check_reader(reader_name, path, points, [a for a in arrays if a], times)


if __name__ == "__main__":
    main(sys.argv)
