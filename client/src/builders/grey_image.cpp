// PGM and PNG readers (grey_image.hpp).
#include "builders/grey_image.hpp"

#include <cctype>
#include <fstream>
#include <iterator>

#include <png.h>

#include "dlsm/base/error.hpp"

namespace dlsm::builders {

namespace {

[[noreturn]] void bad_image(const std::string& name, const std::string& message) {
    throw Error(ErrorCode::InvalidConfig, name + ": " + message);
}

void check_size(std::int64_t width, std::int64_t height, const std::string& name) {
    if (width < 1 || height < 1)
        bad_image(name, "image size " + std::to_string(width) + " x " + std::to_string(height) +
                            " pixels: must be at least 1 x 1");
    if (width * height > kMaxImagePixels) {
        bad_image(name, "image of " + std::to_string(width) + " x " + std::to_string(height) +
                            " pixels is larger than the limit of " +
                            std::to_string(kMaxImagePixels) + " pixels");
    }
}

// Reads PGM header tokens: whitespace-separated unsigned integers, '#' to end of line skipped.
class PgmHeader {
public:
    PgmHeader(std::string_view bytes, const std::string& name) : bytes_(bytes), name_(name) {}

    std::int64_t next(const char* what) {
        skip_space_and_comments();
        std::int64_t value = 0;
        std::size_t digits = 0;
        while (pos_ < bytes_.size() && std::isdigit(static_cast<unsigned char>(bytes_[pos_]))) {
            value = value * 10 + (bytes_[pos_] - '0');
            ++pos_;
            if (++digits > 9)
                bad_image(name_, std::string("PGM ") + what + " has too many digits");
        }
        if (digits == 0) {
            bad_image(name_, std::string("PGM header: expected the ") + what + " at byte " +
                                 std::to_string(pos_));
        }
        return value;
    }
    std::size_t pos() const { return pos_; }

private:
    void skip_space_and_comments() {
        while (pos_ < bytes_.size()) {
            const char ch = bytes_[pos_];
            if (ch == '#') {
                while (pos_ < bytes_.size() && bytes_[pos_] != '\n')
                    ++pos_;
            } else if (std::isspace(static_cast<unsigned char>(ch))) {
                ++pos_;
            } else {
                return;
            }
        }
    }
    std::string_view bytes_;
    const std::string& name_;
    std::size_t pos_ = 2; // after the magic number
};

std::uint8_t to_8bit(std::int64_t value, std::int64_t maxval) {
    return static_cast<std::uint8_t>((value * 255 + maxval / 2) / maxval);
}

} // namespace

GreyImage parse_pgm(std::string_view bytes, const std::string& name) {
    if (bytes.size() < 2 || bytes[0] != 'P' || (bytes[1] != '2' && bytes[1] != '5'))
        bad_image(name, "not a PGM file (expected \"P2\" or \"P5\" at the start)");
    const bool plain = bytes[1] == '2';
    PgmHeader header(bytes, name);
    const std::int64_t width = header.next("width");
    const std::int64_t height = header.next("height");
    const std::int64_t maxval = header.next("maxval");
    check_size(width, height, name);
    if (maxval < 1 || maxval > 65535)
        bad_image(name, "PGM maxval " + std::to_string(maxval) + ": must be in 1..65535");
    GreyImage image;
    image.width = static_cast<int>(width);
    image.height = static_cast<int>(height);
    const auto count = static_cast<std::size_t>(width * height);
    image.pixels.resize(count);
    auto sample_error = [&](std::size_t k, std::int64_t v) {
        bad_image(name, "pixel " + std::to_string(k % static_cast<std::size_t>(width)) + "," +
                            std::to_string(k / static_cast<std::size_t>(width)) + " = " +
                            std::to_string(v) + " exceeds maxval " + std::to_string(maxval));
    };
    if (plain) {
        PgmHeader values = header;
        for (std::size_t k = 0; k < count; ++k) {
            const std::int64_t v = values.next("sample");
            if (v > maxval)
                sample_error(k, v);
            image.pixels[k] = to_8bit(v, maxval);
        }
        return image;
    }
    // P5: exactly one whitespace byte after maxval, then the raster.
    std::size_t pos = header.pos();
    if (pos >= bytes.size() || !std::isspace(static_cast<unsigned char>(bytes[pos])))
        bad_image(name, "PGM header: expected one whitespace byte after maxval");
    ++pos;
    const std::size_t bytes_per_sample = maxval > 255 ? 2 : 1;
    if (bytes.size() - pos < count * bytes_per_sample) {
        bad_image(name, "PGM raster is truncated: " + std::to_string(bytes.size() - pos) +
                            " bytes for " + std::to_string(count) + " samples of " +
                            std::to_string(bytes_per_sample) + " byte(s)");
    }
    for (std::size_t k = 0; k < count; ++k) {
        std::int64_t v = static_cast<unsigned char>(bytes[pos + k * bytes_per_sample]);
        if (bytes_per_sample == 2)
            v = v * 256 + static_cast<unsigned char>(bytes[pos + 2 * k + 1]); // big-endian
        if (v > maxval)
            sample_error(k, v);
        image.pixels[k] = to_8bit(v, maxval);
    }
    return image;
}

GreyImage parse_png(std::string_view bytes, const std::string& name) {
    png_image png{};
    png.version = PNG_IMAGE_VERSION;
    if (!png_image_begin_read_from_memory(&png, bytes.data(), bytes.size()))
        bad_image(name, std::string("cannot decode the PNG: ") + png.message);
    check_size(png.width, png.height, name);
    png.format = PNG_FORMAT_GRAY;
    GreyImage image;
    image.width = static_cast<int>(png.width);
    image.height = static_cast<int>(png.height);
    image.pixels.resize(PNG_IMAGE_SIZE(png));
    if (!png_image_finish_read(&png, nullptr, image.pixels.data(), 0, nullptr)) {
        const std::string message = png.message;
        png_image_free(&png);
        bad_image(name, "cannot decode the PNG: " + message);
    }
    return image;
}

GreyImage read_grey_image(const std::filesystem::path& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in)
        throw Error(ErrorCode::Io, path.string() + ": cannot open the image file");
    std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    if (in.bad())
        throw Error(ErrorCode::Io, path.string() + ": cannot read the image file");
    static constexpr std::string_view kPngSignature("\x89PNG\r\n\x1a\n", 8);
    if (bytes.size() >= 8 && std::string_view(bytes).substr(0, 8) == kPngSignature)
        return parse_png(bytes, path.string());
    if (bytes.size() >= 2 && bytes[0] == 'P' && (bytes[1] == '2' || bytes[1] == '5'))
        return parse_pgm(bytes, path.string());
    bad_image(path.string(), "not a PGM (P2, P5) or PNG image");
}

} // namespace dlsm::builders
