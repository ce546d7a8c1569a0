#pragma once
// dlsm_h5 (used by the formats of common/ only): thin RAII wrappers over the HDF5 C API and the
// checked dataset and attribute helpers the particles.h5 and frame readers/writers are made of.
//
// Contracts:
// - HDF5's automatic error printing is off (init()); every HDF5 failure becomes a dlsm::Error
//   whose message starts with the file name and names the dataset or attribute.
// - Format errors found while reading (missing dataset, wrong class, rank or shape) use the
//   ErrorCode the file was opened with (InvalidModel for particles.h5, InvalidResult for
//   result files); failures to create, write, close or rename files are ErrorCode::Io.
// - Datasets are 1-D [rows] or 2-D [rows, cols], row-major, stored little-endian. Large ones
//   are chunked along the row index (about 1 MiB per chunk, never more rows than exist) with
//   shuffle + deflate level 4; small ones are contiguous. No timestamps are stored, so equal
//   contents give equal files.
// - Nothing is read from outside the file opened (these files come from the network): no
//   external link is traversed (directly or through a soft link), a dataset whose data lives
//   in external raw files or is virtual (VDS) is refused, as is one with a filter HDF5 does not
//   implement itself; filter plugins are never loaded. Refusals name the dataset, never the
//   bytes.

#include <hdf5.h>

#include <array>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <span>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "dlsm/base/error.hpp"

namespace dlsm::h5 {

// Turns HDF5's automatic error printing off for the calling thread. Idempotent and cheap;
// called by every entry point below, and before any other HDF5 call of the program: the first
// call replaces HDF5's own exit handler (H5_term_library) by one that skips the library's
// clean-up once any close has failed (note_close_failure). A file whose close failed (a full
// disk while flushing) is left half torn down by libhdf5 1.10, and closing it again at exit
// crashes (SIGSEGV in H5F__close_cb): such a file is a temp file this code removes anyway.
void init();

// Records that an HDF5 close failed (Handle does it); see init().
void note_close_failure() noexcept;

// Owner of one HDF5 identifier, closed by `Close` in the destructor. Move-only.
template <herr_t (*Close)(hid_t)> class Handle {
public:
    Handle() = default;
    explicit Handle(hid_t id) : id_(id) {}
    Handle(const Handle&) = delete;
    Handle& operator=(const Handle&) = delete;
    Handle(Handle&& other) noexcept : id_(std::exchange(other.id_, H5I_INVALID_HID)) {}
    Handle& operator=(Handle&& other) noexcept {
        if (this != &other) {
            reset();
            id_ = std::exchange(other.id_, H5I_INVALID_HID);
        }
        return *this;
    }
    ~Handle() { reset(); }

    hid_t get() const { return id_; }
    bool valid() const { return id_ >= 0; }
    // Closes now; returns false when HDF5 reports an error (or there was nothing to close).
    bool close() {
        if (!valid())
            return false;
        if (Close(std::exchange(id_, H5I_INVALID_HID)) >= 0)
            return true;
        note_close_failure();
        return false;
    }
    void reset() {
        if (valid() && Close(std::exchange(id_, H5I_INVALID_HID)) < 0)
            note_close_failure();
    }

private:
    hid_t id_ = H5I_INVALID_HID;
};

using FileHandle = Handle<H5Fclose>;
using GroupHandle = Handle<H5Gclose>;
using DatasetHandle = Handle<H5Dclose>;
using DataspaceHandle = Handle<H5Sclose>;
using DatatypeHandle = Handle<H5Tclose>;
using PropListHandle = Handle<H5Pclose>;
using AttributeHandle = Handle<H5Aclose>;
using ObjectHandle = Handle<H5Oclose>;

// The innermost description on HDF5's error stack of the calling thread ("" if none).
std::string last_error();

// A group of an open file, with what error messages need: the file name as shown, the
// group's absolute path ("/" or "/particles") and the ErrorCode of format errors.
class Group {
public:
    Group(GroupHandle handle, std::string file, std::string path, ErrorCode code)
        : handle_(std::move(handle)), file_(std::move(file)), path_(std::move(path)), code_(code) {}

    hid_t id() const { return handle_.get(); }
    const std::string& file() const { return file_; }
    const std::string& path() const { return path_; }
    ErrorCode code() const { return code_; }
    // Absolute path of a child: "/particles" + "id" → "/particles/id".
    std::string path_of(const std::string& child) const;
    // Throws Error(code(), "<file>: <message>").
    [[noreturn]] void fail(const std::string& message) const;
    // Throws Error(Io, "<file>: <message>: <HDF5's description>").
    [[noreturn]] void fail_io(const std::string& message) const;

private:
    GroupHandle handle_;
    std::string file_;
    std::string path_;
    ErrorCode code_;
};

// An open file. Read-only files come from open_file(); writable ones from write_file_atomic_h5.
class File {
public:
    File(FileHandle handle, std::string name, ErrorCode code)
        : handle_(std::move(handle)), name_(std::move(name)), code_(code) {}

    const std::string& name() const { return name_; }
    Group root() const;
    // Closes the file (all objects opened from it must be closed); Error(Io) on failure.
    void close();

private:
    FileHandle handle_;
    std::string name_;
    ErrorCode code_;
};

// Opens an existing file read-only. Error(Io) if it does not exist or cannot be read,
// Error(code) "<path>: is not an HDF5 file" if it exists but is something else.
File open_file(const std::filesystem::path& path, ErrorCode code);

// Writes an HDF5 file atomically: creates the parent folders, creates "<path>.tmp", lets
// `fill` write the contents through the root group, closes and fsyncs the file, renames it over
// `path` and fsyncs the folder. On any failure the temp file is removed and the error
// rethrown; `path` is then untouched. `code` is the ErrorCode of the root group.
void write_file_atomic_h5(const std::filesystem::path& path, ErrorCode code,
                          const std::function<void(const Group& root)>& fill);

Group create_group(const Group& parent, const std::string& name);
// Error(code) "missing group /bonds" or "... is not a group".
Group open_group(const Group& parent, const std::string& name);
// True if `name` is a link in `parent` (a single path component).
bool has_link(const Group& parent, const std::string& name);

// ---------------------------------------------------------------------------------------------
// Datasets

enum class Element { Float64, Float32, Int32, Int64 };

template <class T> struct ElementOf;
template <> struct ElementOf<double> { static constexpr Element value = Element::Float64; };
template <> struct ElementOf<float> { static constexpr Element value = Element::Float32; };
template <> struct ElementOf<std::int32_t> { static constexpr Element value = Element::Int32; };
template <> struct ElementOf<std::int64_t> { static constexpr Element value = Element::Int64; };

// The row count a dataset must have, and the dataset that length comes from (for the
// message), e.g. {N, "/particles/id"}.
struct ExpectedRows {
    std::size_t count = 0;
    std::string like;
};

// Creates `name` in `group` with shape [rows] (cols == 0) or [rows, cols] and writes
// rows × max(cols, 1) elements of `element` from `data` (row-major). Error(Io) on failure.
void write_dataset_raw(const Group& group, const std::string& name, Element element,
                       const void* data, std::size_t rows, std::size_t cols);

// An opened and checked dataset: exists, is a dataset (not an external link), has the integer
// or float class of `element`, rank 1 (cols == 0) or 2 with second dimension cols, and
// `expected->count` rows when given. Each failure throws Error(group.code()) naming the file
// and the dataset, e.g. "particles.h5: dataset /particles/position has shape [10, 2],
// expected [10, 3]".
// A dataset of `rows` rows (× cols, 0: a column) created at once and written in row ranges
// (the same layout, chunking and compression as write_dataset_raw), so a writer never needs
// the whole column in memory. Every row must be written before close().
class DatasetWriter {
public:
    DatasetWriter(const Group& group, const std::string& name, Element element, std::size_t rows,
                  std::size_t cols);
    // Rows [first, first + count) from `data` (count × max(cols, 1) elements).
    void write_rows(const void* data, std::size_t first, std::size_t count);
    void close();

private:
    const Group& group_;
    std::string path_;
    Element element_;
    std::size_t rows_ = 0;
    std::size_t cols_ = 0;
    DatasetHandle dataset_;
};

class DatasetReader {
public:
    DatasetReader(const Group& group, const std::string& name, Element element, std::size_t cols,
                  const std::optional<ExpectedRows>& expected);
    std::size_t rows() const { return rows_; }
    // Reads every element, converted to `element`, into `out` (rows × max(cols, 1) elements).
    // Values outside the range of the memory type are refused (Error(code)), never clipped.
    void read(void* out) const;
    // Reads rows [first, first + count) (first + count ≤ rows()) into `out`, as read() does.
    void read_rows(void* out, std::size_t first, std::size_t count) const;

private:
    const Group& group_;
    std::string path_;
    Element element_;
    std::size_t rows_ = 0;
    std::size_t cols_ = 0;
    DatasetHandle dataset_;
};

// A new dataset of `rows` rows produced chunk by chunk: fill(first, out) fills the out.size()
// rows from `first` (R = T for a column, std::array<T, K> for rows of K), at most chunk_rows at
// a time, so the writer never holds the whole dataset.
template <class T, std::size_t K = 0, class Fill>
void write_chunked(const Group& group, const std::string& name, std::size_t rows,
                   std::size_t chunk_rows, Fill&& fill) {
    using R = std::conditional_t<K == 0, T, std::array<T, K>>;
    static_assert(sizeof(R) == std::max<std::size_t>(K, 1) * sizeof(T), "rows must be packed");
    DatasetWriter writer(group, name, ElementOf<T>::value, rows, K);
    std::vector<R> chunk;
    const std::size_t step = std::max<std::size_t>(chunk_rows, 1);
    for (std::size_t first = 0; first < rows; first += step) {
        chunk.resize(std::min(step, rows - first));
        fill(first, std::span<R>(chunk));
        writer.write_rows(chunk.data(), first, chunk.size());
    }
    writer.close();
}

// Every row of `reader` (opened with R's element type and width), chunk by chunk:
// sink(first, std::span<const R>) with at most chunk_rows rows.
template <class R, class Sink>
void read_chunked(const DatasetReader& reader, std::size_t chunk_rows, Sink&& sink) {
    std::vector<R> chunk;
    const std::size_t step = std::max<std::size_t>(chunk_rows, 1);
    for (std::size_t first = 0; first < reader.rows(); first += step) {
        chunk.resize(std::min(step, reader.rows() - first));
        reader.read_rows(chunk.data(), first, chunk.size());
        sink(first, std::span<const R>(chunk));
    }
}

// Every row of `reader` into `whole`, or, when `sink` is set, to sink(context, first, chunk)
// chunk by chunk instead (whole left empty): the readers' optional column sinks.
template <class T, class Sink, class Context>
void read_whole_or_chunked(const DatasetReader& reader, std::vector<T>& whole, const Sink& sink,
                           const Context& context, std::size_t chunk_rows) {
    if (!sink) {
        whole.resize(reader.rows());
        reader.read(whole.data());
        return;
    }
    read_chunked<T>(reader, chunk_rows, [&](std::size_t first, std::span<const T> chunk) {
        sink(context, first, chunk);
    });
}

template <class T>
void write_column(const Group& group, const std::string& name, std::span<const T> values) {
    write_dataset_raw(group, name, ElementOf<T>::value, values.data(), values.size(), 0);
}
template <class T>
void write_column(const Group& group, const std::string& name, const std::vector<T>& values) {
    write_column(group, name, std::span<const T>(values));
}

template <class T, std::size_t K>
void write_rows(const Group& group, const std::string& name,
                std::span<const std::array<T, K>> rows) {
    static_assert(sizeof(std::array<T, K>) == K * sizeof(T), "rows must be packed");
    write_dataset_raw(group, name, ElementOf<T>::value, rows.data(), rows.size(), K);
}
template <class T, std::size_t K>
void write_rows(const Group& group, const std::string& name,
                const std::vector<std::array<T, K>>& rows) {
    write_rows(group, name, std::span<const std::array<T, K>>(rows));
}

template <class T>
std::vector<T> read_column(const Group& group, const std::string& name,
                           const std::optional<ExpectedRows>& expected = std::nullopt) {
    DatasetReader reader(group, name, ElementOf<T>::value, 0, expected);
    std::vector<T> out(reader.rows());
    reader.read(out.data());
    return out;
}

template <class T, std::size_t K>
std::vector<std::array<T, K>>
read_rows(const Group& group, const std::string& name,
          const std::optional<ExpectedRows>& expected = std::nullopt) {
    static_assert(sizeof(std::array<T, K>) == K * sizeof(T), "rows must be packed");
    DatasetReader reader(group, name, ElementOf<T>::value, K, expected);
    std::vector<std::array<T, K>> out(reader.rows());
    reader.read(out.data());
    return out;
}

// ---------------------------------------------------------------------------------------------
// Attributes: scalars (stored little-endian int32 / int64 / float64) and strings (variable
// length, UTF-8). Writers throw Error(Io); readers throw Error(group.code()) naming the
// attribute when it is missing, not scalar, or of the wrong class. String readers accept fixed
// and variable length strings.

void write_attribute_i32(const Group& group, const std::string& name, std::int32_t value);
void write_attribute_i64(const Group& group, const std::string& name, std::int64_t value);
void write_attribute_f64(const Group& group, const std::string& name, double value);
void write_attribute_string(const Group& group, const std::string& name, const std::string& value);

bool has_attribute(const Group& group, const std::string& name);
std::int64_t read_attribute_int(const Group& group, const std::string& name);
double read_attribute_float(const Group& group, const std::string& name);
std::string read_attribute_string(const Group& group, const std::string& name);

// Reads the root attributes `format` and `version` and checks them: Error(code)
// "<file>: not a <what> file (...)" when `format` is missing or differs from `format`,
// "<file>: format version V is newer than the newest supported version S" for V > S,
// and an error for V < 1. Returns V.
int check_format(const Group& root, const std::string& format, const std::string& what,
                 int supported_version);

} // namespace dlsm::h5
