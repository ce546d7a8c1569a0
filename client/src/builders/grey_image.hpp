#pragma once
// Grey-scale images for the image-based builder: binary and plain PGM (P5, P2; our own reader)
// and PNG (libpng). Colour PNGs are converted to grey by libpng; every image is returned with
// 8-bit grey levels 0–255 (PGM samples scaled by 255 / maxval, rounded).

#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace dlsm::builders {

inline constexpr std::int64_t kMaxImagePixels = std::int64_t{1} << 28; // hostile-input cap

struct GreyImage {
    int width = 0;                    // pixels (columns)
    int height = 0;                   // pixels (rows)
    std::vector<std::uint8_t> pixels; // row-major, row 0 at the top of the picture

    std::uint8_t at(int column, int row) const {
        return pixels[static_cast<std::size_t>(row) * static_cast<std::size_t>(width) +
                      static_cast<std::size_t>(column)];
    }
};

// Parses a PGM (P2 or P5, maxval 1..65535, '#' comments in the header). `name` is used in
// messages. Throws Error(InvalidConfig) naming the file and what is wrong.
GreyImage parse_pgm(std::string_view bytes, const std::string& name);

// Decodes a PNG held in memory. Throws Error(InvalidConfig) with libpng's message.
GreyImage parse_png(std::string_view bytes, const std::string& name);

// Reads a PGM or PNG file, chosen by its first bytes (not by its extension). Throws Error(Io)
// if the file cannot be read, Error(InvalidConfig) for any other format or a malformed image.
GreyImage read_grey_image(const std::filesystem::path& path);

} // namespace dlsm::builders
