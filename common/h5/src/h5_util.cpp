// The HDF5 helpers of dlsm_h5 (h5_util.hpp).
#include "dlsm/h5/h5_util.hpp"
#include "dlsm/base/atomic_file.hpp"

#include <H5PLpublic.h>

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <new>
#include <stdexcept>
#include <system_error>

namespace dlsm::h5 {

namespace fs = std::filesystem;

namespace {

// Chunks of about this many bytes; datasets up to kContiguousBytes are stored contiguous.
constexpr std::size_t kChunkBytes = std::size_t{1} << 20;
constexpr std::size_t kContiguousBytes = std::size_t{64} << 10;
constexpr unsigned kDeflateLevel = 4;

// The innermost description; a failed system call's ("file write failed: time = …, filename =
// …, errno = 28, error message = 'No space left on device', buf = 0x…") shortened to what a
// person needs: "file write failed: No space left on device".
herr_t walk_error(unsigned /*n*/, const H5E_error2_t* err, void* client) {
    auto* out = static_cast<std::string*>(client);
    if (out->empty() && err != nullptr && err->desc != nullptr && err->desc[0] != '\0') {
        std::string desc = err->desc;
        const std::string tag = "error message = '";
        const std::size_t at = desc.find(tag);
        const std::size_t what = desc.find(':');
        if (at != std::string::npos && what != std::string::npos && what < at) {
            const std::size_t end = desc.find('\'', at + tag.size());
            if (end != std::string::npos)
                desc = desc.substr(0, what) + ": " +
                       desc.substr(at + tag.size(), end - at - tag.size());
        }
        *out = std::move(desc);
    }
    return 0;
}

std::atomic<bool> close_failed{false};

// Registered by init() in place of HDF5's own exit handler.
void terminate_library() {
    if (!close_failed.load())
        H5close();
}

struct ElementInfo {
    hid_t memory;
    hid_t file;
    H5T_class_t cls;
    std::size_t size;
    const char* name;
};

ElementInfo info_of(Element element) {
    switch (element) {
    case Element::Float64:
        return {H5T_NATIVE_DOUBLE, H5T_IEEE_F64LE, H5T_FLOAT, sizeof(double), "float64"};
    case Element::Float32:
        return {H5T_NATIVE_FLOAT, H5T_IEEE_F32LE, H5T_FLOAT, sizeof(float), "float32"};
    case Element::Int32:
        return {H5T_NATIVE_INT32, H5T_STD_I32LE, H5T_INTEGER, sizeof(std::int32_t), "int32"};
    case Element::Int64:
        return {H5T_NATIVE_INT64, H5T_STD_I64LE, H5T_INTEGER, sizeof(std::int64_t), "int64"};
    }
    throw Error(ErrorCode::Internal, "h5: unknown element type");
}

const char* class_name(H5T_class_t cls) {
    switch (cls) {
    case H5T_INTEGER:
        return "integer";
    case H5T_FLOAT:
        return "float";
    case H5T_STRING:
        return "string";
    case H5T_BITFIELD:
        return "bitfield";
    case H5T_OPAQUE:
        return "opaque";
    case H5T_COMPOUND:
        return "compound";
    case H5T_REFERENCE:
        return "reference";
    case H5T_ENUM:
        return "enum";
    case H5T_VLEN:
        return "variable-length";
    case H5T_ARRAY:
        return "array";
    default:
        return "unknown";
    }
}

std::string shape_string(const std::vector<hsize_t>& dims) {
    std::string s = "[";
    for (std::size_t k = 0; k < dims.size(); ++k) {
        if (k > 0)
            s += ", ";
        s += std::to_string(dims[k]);
    }
    return s + "]";
}

// Object creation property list without timestamps (reproducible files).
PropListHandle creation_plist(hid_t cls) {
    PropListHandle plist(H5Pcreate(cls));
    if (plist.valid())
        H5Pset_obj_track_times(plist.get(), 0);
    return plist;
}

// Records whether a conversion overflowed, and aborts it (instead of clipping).
struct ConversionState {
    bool out_of_range = false;
};

H5T_conv_ret_t on_conversion_exception(H5T_conv_except_t type, hid_t, hid_t, void*, void*,
                                       void* user) {
    if (type == H5T_CONV_EXCEPT_RANGE_HI || type == H5T_CONV_EXCEPT_RANGE_LOW ||
        type == H5T_CONV_EXCEPT_TRUNCATE) {
        static_cast<ConversionState*>(user)->out_of_range = true;
        return H5T_CONV_ABORT;
    }
    return H5T_CONV_UNHANDLED;
}

// Opens attribute `name` of `group`, checks that it is a scalar (or one element) and returns
// it with its datatype.
std::pair<AttributeHandle, DatatypeHandle> open_scalar_attribute(const Group& group,
                                                                 const std::string& name) {
    init();
    const std::string what = "attribute \"" + name + "\" of " + group.path();
    if (!has_attribute(group, name))
        group.fail("missing " + what);
    AttributeHandle attr(H5Aopen(group.id(), name.c_str(), H5P_DEFAULT));
    if (!attr.valid())
        group.fail("cannot open " + what + ": " + last_error());
    DataspaceHandle space(H5Aget_space(attr.get()));
    if (!space.valid())
        group.fail("cannot read " + what + ": " + last_error());
    const H5S_class_t space_class = H5Sget_simple_extent_type(space.get());
    const hssize_t npoints = H5Sget_simple_extent_npoints(space.get());
    if (!(space_class == H5S_SCALAR || (space_class == H5S_SIMPLE && npoints == 1))) {
        group.fail(what + " is not a scalar");
    }
    DatatypeHandle type(H5Aget_type(attr.get()));
    if (!type.valid())
        group.fail("cannot read " + what + ": " + last_error());
    return {std::move(attr), std::move(type)};
}

void write_scalar_attribute(const Group& group, const std::string& name, hid_t file_type,
                            hid_t memory_type, const void* value) {
    init();
    DataspaceHandle space(H5Screate(H5S_SCALAR));
    if (!space.valid())
        group.fail_io("cannot create attribute \"" + name + "\"");
    AttributeHandle attr(
        H5Acreate2(group.id(), name.c_str(), file_type, space.get(), H5P_DEFAULT, H5P_DEFAULT));
    if (!attr.valid() || H5Awrite(attr.get(), memory_type, value) < 0) {
        group.fail_io("cannot write attribute \"" + name + "\" of " + group.path());
    }
}

void throw_errno(const std::string& message) {
    throw Error(ErrorCode::Io, message + ": " + std::strerror(errno));
}

// Refuses to traverse any external link: whatever the path, no object of another file is
// opened through a file we read (an external link reached through a soft link included).
herr_t deny_external_traversal(const char*, const char*, const char*, const char*, unsigned*, hid_t,
                               void*) {
    return -1;
}

// A link or dataset access property list of class `cls` whose external-link traversal fails.
// Created once per class and kept for the process (HDF5 identifiers are process-wide).
hid_t no_external_links(hid_t cls) {
    const auto make = [](hid_t c) {
        const hid_t plist = H5Pcreate(c);
        if (plist < 0 || H5Pset_elink_cb(plist, deny_external_traversal, nullptr) < 0) {
            throw Error(ErrorCode::Internal, "h5: cannot create an access property list");
        }
        return plist;
    };
    static const hid_t link = make(H5P_LINK_ACCESS);
    static const hid_t group = make(H5P_GROUP_ACCESS);
    static const hid_t dataset = make(H5P_DATASET_ACCESS);
    if (cls == H5P_GROUP_ACCESS)
        return group;
    if (cls == H5P_DATASET_ACCESS)
        return dataset;
    return link;
}

// Refuses link `name` of `group` when it is an external link, with a message naming `what`
// (the access lists above refuse any traversal anyway; this names the link itself).
void refuse_external_link(const Group& group, const std::string& name, const std::string& what) {
    H5L_info_t link{};
    if (H5Lget_info(group.id(), name.c_str(), &link, H5P_DEFAULT) < 0)
        group.fail("cannot inspect " + what + ": " + last_error());
    if (link.type == H5L_TYPE_EXTERNAL)
        group.fail(what + " is an external link (refused)");
}

// The filters HDF5 itself implements; any other (user-defined, id >= 256) would be loaded as
// a plugin and run on bytes from the network.
bool is_builtin_filter(H5Z_filter_t id) {
    return id == H5Z_FILTER_DEFLATE || id == H5Z_FILTER_SHUFFLE || id == H5Z_FILTER_FLETCHER32 ||
           id == H5Z_FILTER_SZIP || id == H5Z_FILTER_NBIT || id == H5Z_FILTER_SCALEOFFSET;
}

// Refuses a dataset whose data is not stored inside its own file: external raw files
// (H5Pset_external: any file the reader can read, /etc/shadow included), virtual datasets
// (their sources are other datasets, of any file), and filters HDF5 does not implement.
// The message names the dataset and what it asks for, never the contents.
void check_storage(const Group& group, hid_t dataset, const std::string& what) {
    PropListHandle dcpl(H5Dget_create_plist(dataset));
    if (!dcpl.valid())
        group.fail("cannot read the storage properties of " + what + ": " + last_error());
    const H5D_layout_t layout = H5Pget_layout(dcpl.get());
    if (layout == H5D_VIRTUAL) {
        group.fail(what + " is a virtual dataset (its data would come from other datasets or "
                          "files; refused)");
    }
    if (layout < 0)
        group.fail("cannot read the layout of " + what + ": " + last_error());
    const int external = H5Pget_external_count(dcpl.get());
    if (external != 0) {
        group.fail(what + " stores its data in " +
                   (external > 0 ? std::to_string(external) : std::string("unknown")) +
                   " external file(s) (refused: the data must be inside the file)");
    }
    const int nfilters = H5Pget_nfilters(dcpl.get());
    if (nfilters < 0)
        group.fail("cannot read the filters of " + what + ": " + last_error());
    for (int k = 0; k < nfilters; ++k) {
        unsigned flags = 0;
        std::size_t n_values = 0;
        unsigned config = 0;
        const H5Z_filter_t id = H5Pget_filter2(dcpl.get(), unsigned(k), &flags, &n_values, nullptr,
                                               0, nullptr, &config);
        if (id < 0)
            group.fail("cannot read the filters of " + what + ": " + last_error());
        if (!is_builtin_filter(id)) {
            group.fail(what + " uses filter " + std::to_string(id) +
                       " (refused: only HDF5's own deflate, shuffle, fletcher32, szip, nbit and "
                       "scale-offset filters are read)");
        }
    }
}

} // namespace

void init() {
    static const bool exit_handler = [] {
        H5dont_atexit();
        return std::atexit(terminate_library) == 0;
    }();
    (void)exit_handler;
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
    // Filter plugins are never loaded: a file from the network must not choose code to run.
    static const bool no_plugins = H5PLset_loading_state(0) >= 0;
    (void)no_plugins;
}

void note_close_failure() noexcept {
    close_failed.store(true);
}

std::string last_error() {
    std::string out;
    H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, walk_error, &out);
    return out;
}

// ---------------------------------------------------------------------------------------------
// Group and File

std::string Group::path_of(const std::string& child) const {
    return path_ == "/" ? "/" + child : path_ + "/" + child;
}

void Group::fail(const std::string& message) const {
    throw Error(code_, file_ + ": " + message);
}

void Group::fail_io(const std::string& message) const {
    const std::string detail = last_error();
    throw Error(ErrorCode::Io, file_ + ": " + message + (detail.empty() ? "" : ": " + detail));
}

Group File::root() const {
    init();
    GroupHandle g(H5Gopen2(handle_.get(), "/", H5P_DEFAULT));
    if (!g.valid()) {
        throw Error(code_, name_ + ": cannot open the root group: " + last_error());
    }
    return Group(std::move(g), name_, "/", code_);
}

void File::close() {
    init();
    if (handle_.valid() && !handle_.close()) {
        throw Error(ErrorCode::Io, name_ + ": cannot close the file: " + last_error());
    }
}

File open_file(const fs::path& path, ErrorCode code) {
    init();
    const std::string name = path.string();
    std::error_code ec;
    const fs::file_status status = fs::status(path, ec);
    if (ec || !fs::exists(status)) {
        throw Error(ErrorCode::Io,
                    name + ": cannot open: " + (ec ? ec.message() : std::string("no such file")));
    }
    if (!fs::is_regular_file(status)) {
        throw Error(ErrorCode::Io, name + ": cannot open: not a regular file");
    }
    {
        // Readable at all? (H5Fis_hdf5 does not tell "unreadable" from "not HDF5".)
        const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
        if (fd < 0)
            throw_errno(name + ": cannot open");
        ::close(fd);
    }
    const htri_t is_hdf5 = H5Fis_hdf5(path.c_str());
    if (is_hdf5 == 0)
        throw Error(code, name + ": is not an HDF5 file");
    if (is_hdf5 < 0)
        throw Error(code, name + ": is not an HDF5 file (" + last_error() + ")");

    PropListHandle fapl(H5Pcreate(H5P_FILE_ACCESS));
    // Lock when the file system supports it; do not fail where locking is disabled.
    if (fapl.valid())
        H5Pset_file_locking(fapl.get(), 1, 1);
    FileHandle file(H5Fopen(path.c_str(), H5F_ACC_RDONLY, fapl.valid() ? fapl.get() : H5P_DEFAULT));
    if (!file.valid())
        throw Error(code, name + ": cannot open HDF5 file: " + last_error());
    return File(std::move(file), name, code);
}

void write_file_atomic_h5(const fs::path& path, ErrorCode code,
                          const std::function<void(const Group& root)>& fill) {
    init();
    const std::string name = path.string();
    const fs::path tmp = temp_path_of(path);
    std::error_code ec;
    if (path.has_parent_path()) {
        fs::create_directories(path.parent_path(), ec);
        if (ec) {
            throw Error(ErrorCode::Io, name + ": cannot create folder " +
                                           path.parent_path().string() + ": " + ec.message());
        }
    }
    try {
        {
            PropListHandle fcpl(H5Pcreate(H5P_FILE_CREATE));
            PropListHandle fapl(H5Pcreate(H5P_FILE_ACCESS));
            if (fapl.valid()) {
                H5Pset_file_locking(fapl.get(), 1, 1);
                // Closing fails while objects are open, rather than leaving the file open
                // (and incomplete) behind our fsync and rename.
                H5Pset_fclose_degree(fapl.get(), H5F_CLOSE_SEMI);
            }
            FileHandle handle(H5Fcreate(tmp.c_str(), H5F_ACC_TRUNC,
                                        fcpl.valid() ? fcpl.get() : H5P_DEFAULT,
                                        fapl.valid() ? fapl.get() : H5P_DEFAULT));
            if (!handle.valid()) {
                throw Error(ErrorCode::Io,
                            name + ": cannot create " + tmp.string() + ": " + last_error());
            }
            File file(std::move(handle), name, code);
            {
                const Group root = file.root();
                fill(root);
            }
            file.close();
        }
        commit_temp_file(tmp, path);
    } catch (...) {
        fs::remove(tmp, ec);
        throw;
    }
}

Group create_group(const Group& parent, const std::string& name) {
    init();
    PropListHandle gcpl = creation_plist(H5P_GROUP_CREATE);
    GroupHandle g(H5Gcreate2(parent.id(), name.c_str(), H5P_DEFAULT,
                             gcpl.valid() ? gcpl.get() : H5P_DEFAULT, H5P_DEFAULT));
    if (!g.valid())
        parent.fail_io("cannot create group " + parent.path_of(name));
    return Group(std::move(g), parent.file(), parent.path_of(name), parent.code());
}

bool has_link(const Group& parent, const std::string& name) {
    init();
    return H5Lexists(parent.id(), name.c_str(), H5P_DEFAULT) > 0;
}

Group open_group(const Group& parent, const std::string& name) {
    init();
    const std::string path = parent.path_of(name);
    if (!has_link(parent, name))
        parent.fail("missing group " + path);
    refuse_external_link(parent, name, "group " + path);
    ObjectHandle object(H5Oopen(parent.id(), name.c_str(), no_external_links(H5P_LINK_ACCESS)));
    if (!object.valid())
        parent.fail("cannot open group " + path + ": " + last_error());
    if (H5Iget_type(object.get()) != H5I_GROUP)
        parent.fail(path + " is not a group");
    object.reset();
    GroupHandle g(H5Gopen2(parent.id(), name.c_str(), no_external_links(H5P_GROUP_ACCESS)));
    if (!g.valid())
        parent.fail("cannot open group " + path + ": " + last_error());
    return Group(std::move(g), parent.file(), path, parent.code());
}

// ---------------------------------------------------------------------------------------------
// Datasets

namespace {
// Rows [first, first + count) of a dataset of `cols` columns (0: a column): the file space with
// them selected and a memory space of their shape.
struct RowSelection {
    DataspaceHandle file, memory;
    bool selected = false;
    RowSelection(const DatasetHandle& dataset, std::size_t first, std::size_t count,
                 std::size_t cols)
        : file(H5Dget_space(dataset.get())) {
        const hsize_t start[2] = {hsize_t(first), 0};
        const hsize_t size[2] = {hsize_t(count), hsize_t(cols)};
        memory = DataspaceHandle(H5Screate_simple(cols == 0 ? 1 : 2, size, nullptr));
        selected =
            file.valid() && memory.valid() &&
            H5Sselect_hyperslab(file.get(), H5S_SELECT_SET, start, nullptr, size, nullptr) >= 0;
    }
    bool valid() const { return selected; }
};
} // namespace

DatasetWriter::DatasetWriter(const Group& group, const std::string& name, Element element,
                             std::size_t rows, std::size_t cols)
    : group_(group), path_(group.path_of(name)), element_(element), rows_(rows), cols_(cols) {
    init();
    const ElementInfo info = info_of(element);
    const std::size_t width = std::max<std::size_t>(cols, 1);
    const std::size_t row_bytes = width * info.size;
    if (rows > std::numeric_limits<std::size_t>::max() / row_bytes) {
        group.fail_io("dataset " + path_ + " is too large");
    }
    const std::vector<hsize_t> dims =
        cols == 0 ? std::vector<hsize_t>{rows} : std::vector<hsize_t>{rows, cols};
    DataspaceHandle space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr));
    if (!space.valid())
        group.fail_io("cannot create the dataspace of dataset " + path_);

    PropListHandle dcpl = creation_plist(H5P_DATASET_CREATE);
    if (!dcpl.valid())
        group.fail_io("cannot create dataset " + path_);
    if (rows * row_bytes > kContiguousBytes) {
        const std::size_t chunk_rows = std::clamp<std::size_t>(kChunkBytes / row_bytes, 1, rows);
        std::vector<hsize_t> chunk = dims;
        chunk[0] = chunk_rows;
        if (H5Pset_chunk(dcpl.get(), static_cast<int>(chunk.size()), chunk.data()) < 0 ||
            H5Pset_shuffle(dcpl.get()) < 0 || H5Pset_deflate(dcpl.get(), kDeflateLevel) < 0) {
            group.fail_io("cannot set the chunking and compression of dataset " + path_);
        }
    }
    dataset_ = DatasetHandle(H5Dcreate2(group.id(), name.c_str(), info.file, space.get(),
                                        H5P_DEFAULT, dcpl.get(), H5P_DEFAULT));
    if (!dataset_.valid())
        group.fail_io("cannot create dataset " + path_);
}

void DatasetWriter::write_rows(const void* data, std::size_t first, std::size_t count) {
    if (first > rows_ || count > rows_ - first) {
        group_.fail_io("cannot write rows " + std::to_string(first) + "+" + std::to_string(count) +
                       " of dataset " + path_ + " (" + std::to_string(rows_) + " rows)");
    }
    if (count == 0)
        return;
    const ElementInfo info = info_of(element_);
    if (first == 0 && count == rows_) {
        if (H5Dwrite(dataset_.get(), info.memory, H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0)
            group_.fail_io("cannot write dataset " + path_);
        return;
    }
    const RowSelection rows(dataset_, first, count, cols_);
    if (!rows.valid() || H5Dwrite(dataset_.get(), info.memory, rows.memory.get(), rows.file.get(),
                                  H5P_DEFAULT, data) < 0) {
        group_.fail_io("cannot write rows of dataset " + path_);
    }
}

void DatasetWriter::close() {
    if (!dataset_.close())
        group_.fail_io("cannot close dataset " + path_);
}

void write_dataset_raw(const Group& group, const std::string& name, Element element,
                       const void* data, std::size_t rows, std::size_t cols) {
    DatasetWriter writer(group, name, element, rows, cols);
    writer.write_rows(data, 0, rows);
    writer.close();
}

DatasetReader::DatasetReader(const Group& group, const std::string& name, Element element,
                             std::size_t cols, const std::optional<ExpectedRows>& expected)
    : group_(group), path_(group.path_of(name)), element_(element), cols_(cols) {
    init();
    const ElementInfo info = info_of(element);
    const std::string what = "dataset " + path_;
    if (!has_link(group, name))
        group.fail("missing " + what);

    refuse_external_link(group, name, what);
    {
        ObjectHandle object(H5Oopen(group.id(), name.c_str(), no_external_links(H5P_LINK_ACCESS)));
        if (!object.valid())
            group.fail("cannot open " + what + ": " + last_error());
        if (H5Iget_type(object.get()) != H5I_DATASET)
            group.fail(path_ + " is not a dataset");
    }
    dataset_ =
        DatasetHandle(H5Dopen2(group.id(), name.c_str(), no_external_links(H5P_DATASET_ACCESS)));
    if (!dataset_.valid())
        group.fail("cannot open " + what + ": " + last_error());
    check_storage(group, dataset_.get(), what);

    {
        DatatypeHandle type(H5Dget_type(dataset_.get()));
        if (!type.valid())
            group.fail("cannot read the type of " + what + ": " + last_error());
        const H5T_class_t cls = H5Tget_class(type.get());
        if (cls != info.cls) {
            group.fail(what + " has class " + class_name(cls) + ", expected " +
                       class_name(info.cls) + " (" + info.name + ")");
        }
        // The element size is the file's: HDF5 sizes its conversion buffers by it (a corrupt
        // type of gigabytes per element exhausts memory in H5Dread). We read numbers of at most
        // 8 bytes.
        const std::size_t bytes = H5Tget_size(type.get());
        if (bytes == 0 || bytes > 8) {
            group.fail(what + " has elements of " + std::to_string(bytes) + " bytes, expected " +
                       info.name + " (at most 8 bytes)");
        }
    }

    DataspaceHandle space(H5Dget_space(dataset_.get()));
    if (!space.valid())
        group.fail("cannot read the shape of " + what + ": " + last_error());
    std::vector<hsize_t> dims;
    if (H5Sget_simple_extent_type(space.get()) == H5S_SIMPLE) {
        const int rank = H5Sget_simple_extent_ndims(space.get());
        if (rank < 0)
            group.fail("cannot read the shape of " + what + ": " + last_error());
        dims.resize(static_cast<std::size_t>(rank));
        if (rank > 0 && H5Sget_simple_extent_dims(space.get(), dims.data(), nullptr) < 0) {
            group.fail("cannot read the shape of " + what + ": " + last_error());
        }
    }
    const std::size_t want_rank = cols == 0 ? 1 : 2;
    const bool shape_ok = dims.size() == want_rank && (cols == 0 || dims[1] == cols) &&
                          (!expected || dims[0] == expected->count);
    if (!shape_ok) {
        std::vector<hsize_t> want;
        const hsize_t want_rows = expected ? expected->count : (dims.empty() ? 0 : dims[0]);
        want.push_back(want_rows);
        if (cols != 0)
            want.push_back(cols);
        std::string message = what + " has shape " + shape_string(dims) + ", expected ";
        if (!expected && dims.empty()) {
            message += cols == 0 ? "[n]" : "[n, " + std::to_string(cols) + "]";
        } else {
            message += shape_string(want);
        }
        if (expected && !expected->like.empty() && !dims.empty() && dims[0] != expected->count) {
            message += " (the length of " + expected->like + ")";
        }
        group.fail(message);
    }
    const hsize_t max_rows =
        std::numeric_limits<std::ptrdiff_t>::max() / (std::max<std::size_t>(cols, 1) * info.size);
    if (dims[0] > max_rows)
        group.fail(what + " is too large (" + shape_string(dims) + ")");
    rows_ = static_cast<std::size_t>(dims[0]);
}

void DatasetReader::read(void* out) const {
    if (rows_ == 0)
        return;
    const ElementInfo info = info_of(element_);
    const std::string what = "dataset " + path_;
    ConversionState state;
    PropListHandle dxpl(H5Pcreate(H5P_DATASET_XFER));
    if (!dxpl.valid() || H5Pset_type_conv_cb(dxpl.get(), on_conversion_exception, &state) < 0) {
        group_.fail_io("cannot read " + what);
    }
    if (H5Dread(dataset_.get(), info.memory, H5S_ALL, H5S_ALL, dxpl.get(), out) < 0) {
        if (state.out_of_range) {
            group_.fail(what + " holds values outside the range of " + info.name);
        }
        group_.fail("cannot read " + what + ": " + last_error());
    }
}

void DatasetReader::read_rows(void* out, std::size_t first, std::size_t count) const {
    if (count == 0)
        return;
    const ElementInfo info = info_of(element_);
    const std::string what = "dataset " + path_;
    if (first > rows_ || count > rows_ - first)
        group_.fail("cannot read rows " + std::to_string(first) + "+" + std::to_string(count) +
                    " of " + what + " (" + std::to_string(rows_) + " rows)");
    ConversionState state;
    PropListHandle dxpl(H5Pcreate(H5P_DATASET_XFER));
    if (!dxpl.valid() || H5Pset_type_conv_cb(dxpl.get(), on_conversion_exception, &state) < 0) {
        group_.fail_io("cannot read " + what);
    }
    const RowSelection rows(dataset_, first, count, cols_);
    if (!rows.valid())
        group_.fail("cannot select rows of " + what + ": " + last_error());
    if (H5Dread(dataset_.get(), info.memory, rows.memory.get(), rows.file.get(), dxpl.get(), out) <
        0) {
        if (state.out_of_range) {
            group_.fail(what + " holds values outside the range of " + info.name);
        }
        group_.fail("cannot read " + what + ": " + last_error());
    }
}

// ---------------------------------------------------------------------------------------------
// Attributes

void write_attribute_i32(const Group& group, const std::string& name, std::int32_t value) {
    write_scalar_attribute(group, name, H5T_STD_I32LE, H5T_NATIVE_INT32, &value);
}

void write_attribute_i64(const Group& group, const std::string& name, std::int64_t value) {
    write_scalar_attribute(group, name, H5T_STD_I64LE, H5T_NATIVE_INT64, &value);
}

void write_attribute_f64(const Group& group, const std::string& name, double value) {
    write_scalar_attribute(group, name, H5T_IEEE_F64LE, H5T_NATIVE_DOUBLE, &value);
}

void write_attribute_string(const Group& group, const std::string& name, const std::string& value) {
    init();
    DatatypeHandle type(H5Tcopy(H5T_C_S1));
    if (!type.valid() || H5Tset_size(type.get(), H5T_VARIABLE) < 0 ||
        H5Tset_cset(type.get(), H5T_CSET_UTF8) < 0) {
        group.fail_io("cannot create the type of attribute \"" + name + "\"");
    }
    const char* c_str = value.c_str();
    write_scalar_attribute(group, name, type.get(), type.get(), &c_str);
}

bool has_attribute(const Group& group, const std::string& name) {
    init();
    return H5Aexists(group.id(), name.c_str()) > 0;
}

std::int64_t read_attribute_int(const Group& group, const std::string& name) {
    auto [attr, type] = open_scalar_attribute(group, name);
    const std::string what = "attribute \"" + name + "\" of " + group.path();
    const H5T_class_t cls = H5Tget_class(type.get());
    if (cls != H5T_INTEGER) {
        group.fail(what + " has class " + class_name(cls) + ", expected integer");
    }
    std::int64_t value = 0;
    if (H5Aread(attr.get(), H5T_NATIVE_INT64, &value) < 0) {
        group.fail("cannot read " + what + ": " + last_error());
    }
    return value;
}

double read_attribute_float(const Group& group, const std::string& name) {
    auto [attr, type] = open_scalar_attribute(group, name);
    const std::string what = "attribute \"" + name + "\" of " + group.path();
    const H5T_class_t cls = H5Tget_class(type.get());
    if (cls != H5T_FLOAT)
        group.fail(what + " has class " + class_name(cls) + ", expected float");
    double value = 0;
    if (H5Aread(attr.get(), H5T_NATIVE_DOUBLE, &value) < 0) {
        group.fail("cannot read " + what + ": " + last_error());
    }
    return value;
}

std::string read_attribute_string(const Group& group, const std::string& name) {
    auto [attr, type] = open_scalar_attribute(group, name);
    const std::string what = "attribute \"" + name + "\" of " + group.path();
    const H5T_class_t cls = H5Tget_class(type.get());
    if (cls != H5T_STRING) {
        group.fail(what + " has class " + class_name(cls) + ", expected string");
    }
    const htri_t variable = H5Tis_variable_str(type.get());
    if (variable < 0)
        group.fail("cannot read " + what + ": " + last_error());
    DatatypeHandle memory(H5Tcopy(H5T_C_S1));
    if (!memory.valid() || H5Tset_cset(memory.get(), H5Tget_cset(type.get())) < 0) {
        group.fail("cannot read " + what + ": " + last_error());
    }
    if (variable > 0) {
        if (H5Tset_size(memory.get(), H5T_VARIABLE) < 0) {
            group.fail("cannot read " + what + ": " + last_error());
        }
        char* c_str = nullptr;
        if (H5Aread(attr.get(), memory.get(), &c_str) < 0) {
            group.fail("cannot read " + what + ": " + last_error());
        }
        std::string value = c_str != nullptr ? std::string(c_str) : std::string();
        H5free_memory(c_str);
        return value;
    }
    const std::size_t size = H5Tget_size(type.get());
    if (size == 0 || size > (std::size_t{1} << 20))
        group.fail(what + " has an invalid size");
    if (H5Tset_size(memory.get(), size) < 0 ||
        H5Tset_strpad(memory.get(), H5Tget_strpad(type.get())) < 0) {
        group.fail("cannot read " + what + ": " + last_error());
    }
    std::string buffer(size, '\0');
    if (H5Aread(attr.get(), memory.get(), buffer.data()) < 0) {
        group.fail("cannot read " + what + ": " + last_error());
    }
    // Null-terminated, null-padded or space-padded: cut at the first NUL, drop pad spaces.
    buffer.resize(std::strlen(buffer.c_str()));
    if (H5Tget_strpad(type.get()) == H5T_STR_SPACEPAD) {
        while (!buffer.empty() && buffer.back() == ' ')
            buffer.pop_back();
    }
    return buffer;
}

int check_format(const Group& root, const std::string& format, const std::string& what,
                 int supported_version) {
    if (!has_attribute(root, "format")) {
        root.fail("not a " + what + " file (no \"format\" attribute on /)");
    }
    std::string found;
    try {
        found = read_attribute_string(root, "format");
    } catch (const Error&) {
        root.fail("not a " + what + " file (the \"format\" attribute on / is not a string)");
    }
    if (found != format) {
        root.fail("not a " + what + " file (format = \"" + found + "\", expected \"" + format +
                  "\")");
    }
    const std::int64_t version = read_attribute_int(root, "version");
    if (version > supported_version) {
        root.fail("format version " + std::to_string(version) +
                  " is newer than the newest supported version " +
                  std::to_string(supported_version) + " (update dlsm to read it)");
    }
    if (version < 1)
        root.fail("invalid format version " + std::to_string(version));
    return static_cast<int>(version);
}

} // namespace dlsm::h5
