// beamrad's OpenImageIO shim. See oiio_shim.h for the contract; the one rule that matters
// here is that no C++ exception may unwind into Rust, so every entry point is a
// try/catch(...) around a helper that reports failure through the caller's buffer.

#include "oiio_shim.h"

#include <OpenImageIO/imageio.h>

#include <cstring>
#include <exception>
#include <limits>
#include <memory>
#include <string>
#include <vector>

using OIIO::ImageInput;
using OIIO::ImageOutput;
using OIIO::ImageSpec;
using OIIO::TypeDesc;

struct BeamradImageInput {
    std::unique_ptr<ImageInput> input;
};

namespace {

void copy_message(char* err, size_t err_len, const std::string& message) {
    if (err == nullptr || err_len == 0) {
        return;
    }
    size_t n = message.size() < err_len - 1 ? message.size() : err_len - 1;
    std::memcpy(err, message.data(), n);
    err[n] = '\0';
}

// OIIO keeps errors both per object and per thread (for failed factory calls); take whichever
// has something to say.
std::string oiio_error(const std::string& object_error) {
    if (!object_error.empty()) {
        return object_error;
    }
    std::string global = OIIO::geterror();
    return global.empty() ? std::string("unknown OpenImageIO error") : global;
}

// Runs `body`, turning any escaping exception into BEAMRAD_OIIO_ERROR with its message.
template <typename F> int guarded(char* err, size_t err_len, F body) {
    try {
        return body();
    } catch (const std::exception& e) {
        copy_message(err, err_len, std::string("C++ exception: ") + e.what());
    } catch (...) {
        copy_message(err, err_len, "unknown C++ exception");
    }
    return BEAMRAD_OIIO_ERROR;
}

bool fits_int(uint32_t v) { return v <= uint32_t(std::numeric_limits<int>::max()); }

int write_rgb(const char* path, const BeamradImageWindow& window, const void* pixels,
              TypeDesc memory_type, TypeDesc file_type, const char* const* names,
              const char* const* values, size_t attribute_count, char* err, size_t err_len) {
    if (path == nullptr || pixels == nullptr || window.width == 0 || window.height == 0 ||
        !fits_int(window.width) || !fits_int(window.height) || !fits_int(window.full_width) ||
        !fits_int(window.full_height) ||
        (attribute_count > 0 && (names == nullptr || values == nullptr))) {
        copy_message(err, err_len, "invalid arguments (null pointer or bad image size)");
        return BEAMRAD_OIIO_BAD_ARGUMENT;
    }
    std::unique_ptr<ImageOutput> out = ImageOutput::create(path);
    if (!out) {
        copy_message(err, err_len, oiio_error(""));
        return BEAMRAD_OIIO_ERROR;
    }
    ImageSpec spec(int(window.width), int(window.height), 3, file_type);
    spec.x = window.x;
    spec.y = window.y;
    spec.full_x = window.full_x;
    spec.full_y = window.full_y;
    spec.full_width = int(window.full_width);
    spec.full_height = int(window.full_height);
    for (size_t i = 0; i < attribute_count; ++i) {
        if (names[i] == nullptr || values[i] == nullptr) {
            copy_message(err, err_len, "invalid arguments (null attribute name or value)");
            return BEAMRAD_OIIO_BAD_ARGUMENT;
        }
        spec.attribute(names[i], values[i]);
    }
    if (!out->open(path, spec)) {
        copy_message(err, err_len, oiio_error(out->geterror()));
        return BEAMRAD_OIIO_ERROR;
    }
    bool wrote = out->write_image(memory_type, pixels);
    // Close even after a failed write so the file handle is released; report the first error.
    std::string write_error = wrote ? std::string() : oiio_error(out->geterror());
    bool closed = out->close();
    if (!wrote) {
        copy_message(err, err_len, write_error);
        return BEAMRAD_OIIO_ERROR;
    }
    if (!closed) {
        copy_message(err, err_len, oiio_error(out->geterror()));
        return BEAMRAD_OIIO_ERROR;
    }
    return BEAMRAD_OIIO_OK;
}

}  // namespace

extern "C" int beamrad_oiio_write_rgb_f32(const char* path, const BeamradImageWindow* window,
                                          const float* rgb, int pixel_type,
                                          const char* const* names, const char* const* values,
                                          size_t attribute_count, char* err, size_t err_len) {
    return guarded(err, err_len, [&]() -> int {
        if (window == nullptr) {
            copy_message(err, err_len, "invalid arguments (null window)");
            return BEAMRAD_OIIO_BAD_ARGUMENT;
        }
        TypeDesc file_type;
        switch (pixel_type) {
        case BEAMRAD_OIIO_PIXEL_FLOAT: file_type = TypeDesc::FLOAT; break;
        case BEAMRAD_OIIO_PIXEL_HALF: file_type = TypeDesc::HALF; break;
        default:
            copy_message(err, err_len, "unknown pixel type " + std::to_string(pixel_type));
            return BEAMRAD_OIIO_BAD_ARGUMENT;
        }
        return write_rgb(path, *window, rgb, TypeDesc::FLOAT, file_type, names, values,
                         attribute_count, err, err_len);
    });
}

extern "C" int beamrad_oiio_write_rgb_u8(const char* path, uint32_t width, uint32_t height,
                                         const uint8_t* rgb, char* err, size_t err_len) {
    return guarded(err, err_len, [&]() -> int {
        BeamradImageWindow whole{0, 0, width, height, 0, 0, width, height};
        return write_rgb(path, whole, rgb, TypeDesc::UINT8, TypeDesc::UINT8, nullptr, nullptr, 0,
                         err, err_len);
    });
}

extern "C" int beamrad_oiio_open(const char* path, BeamradImageInput** out, uint32_t* width,
                                 uint32_t* height, uint32_t* channels, char* err,
                                 size_t err_len) {
    return guarded(err, err_len, [&]() -> int {
        if (path == nullptr || out == nullptr || width == nullptr || height == nullptr ||
            channels == nullptr) {
            copy_message(err, err_len, "invalid arguments (null pointer)");
            return BEAMRAD_OIIO_BAD_ARGUMENT;
        }
        *out = nullptr;
        std::unique_ptr<ImageInput> input = ImageInput::open(path);
        if (!input) {
            copy_message(err, err_len, oiio_error(""));
            return BEAMRAD_OIIO_ERROR;
        }
        const ImageSpec& spec = input->spec();
        if (spec.width <= 0 || spec.height <= 0 || spec.nchannels <= 0) {
            copy_message(err, err_len, "image has no pixels");
            return BEAMRAD_OIIO_ERROR;
        }
        if (spec.depth > 1) {
            copy_message(err, err_len, "volume images (depth > 1) are not supported");
            return BEAMRAD_OIIO_ERROR;
        }
        *width = uint32_t(spec.width);
        *height = uint32_t(spec.height);
        *channels = uint32_t(spec.nchannels);
        *out = new BeamradImageInput{std::move(input)};
        return BEAMRAD_OIIO_OK;
    });
}

extern "C" int beamrad_oiio_read_rgb(BeamradImageInput* handle, float* rgb, size_t capacity,
                                     char* err, size_t err_len) {
    return guarded(err, err_len, [&]() -> int {
        if (handle == nullptr || rgb == nullptr) {
            copy_message(err, err_len, "invalid arguments (null pointer)");
            return BEAMRAD_OIIO_BAD_ARGUMENT;
        }
        const ImageSpec& spec = handle->input->spec();
        size_t pixels = size_t(spec.width) * size_t(spec.height);
        size_t nch = size_t(spec.nchannels);
        if (pixels > std::numeric_limits<size_t>::max() / (nch > 3 ? nch : 3) ||
            capacity < pixels * 3) {
            copy_message(err, err_len, "output buffer too small for " + std::to_string(spec.width) +
                                        "x" + std::to_string(spec.height) + " RGB pixels");
            return BEAMRAD_OIIO_BAD_ARGUMENT;
        }
        // Read every channel (so OIIO never has to drop or invent any), then map to RGB here.
        std::vector<float> all(pixels * nch);
        if (!handle->input->read_image(0, 0, 0, int(nch), TypeDesc::FLOAT, all.data())) {
            copy_message(err, err_len, oiio_error(handle->input->geterror()));
            return BEAMRAD_OIIO_ERROR;
        }
        for (size_t i = 0; i < pixels; ++i) {
            const float* src = &all[i * nch];
            float* dst = &rgb[i * 3];
            if (nch >= 3) {
                dst[0] = src[0];
                dst[1] = src[1];
                dst[2] = src[2];
            } else {
                // Grey, or grey + alpha: replicate grey, drop alpha.
                dst[0] = dst[1] = dst[2] = src[0];
            }
        }
        return BEAMRAD_OIIO_OK;
    });
}

extern "C" int beamrad_oiio_window(BeamradImageInput* handle, BeamradImageWindow* window,
                                   char* err, size_t err_len) {
    return guarded(err, err_len, [&]() -> int {
        if (handle == nullptr || window == nullptr) {
            copy_message(err, err_len, "invalid arguments (null pointer)");
            return BEAMRAD_OIIO_BAD_ARGUMENT;
        }
        const ImageSpec& spec = handle->input->spec();
        // beamrad_oiio_open refused empty images; a negative display size is as corrupt.
        if (spec.full_width < 0 || spec.full_height < 0) {
            copy_message(err, err_len, "the display window has a negative size");
            return BEAMRAD_OIIO_ERROR;
        }
        window->x = spec.x;
        window->y = spec.y;
        window->width = uint32_t(spec.width);
        window->height = uint32_t(spec.height);
        window->full_x = spec.full_x;
        window->full_y = spec.full_y;
        window->full_width = uint32_t(spec.full_width);
        window->full_height = uint32_t(spec.full_height);
        return BEAMRAD_OIIO_OK;
    });
}

extern "C" int beamrad_oiio_string_attribute(BeamradImageInput* handle, const char* name,
                                             char* value, size_t value_len, int* found,
                                             char* err, size_t err_len) {
    return guarded(err, err_len, [&]() -> int {
        if (handle == nullptr || name == nullptr || value == nullptr || value_len == 0 ||
            found == nullptr) {
            copy_message(err, err_len, "invalid arguments (null pointer or empty buffer)");
            return BEAMRAD_OIIO_BAD_ARGUMENT;
        }
        *found = 0;
        value[0] = '\0';
        const OIIO::ParamValue* p =
            handle->input->spec().find_attribute(name, TypeDesc::STRING);
        if (p == nullptr) {
            return BEAMRAD_OIIO_OK;
        }
        std::string text = p->get_string();
        if (text.size() >= value_len) {
            copy_message(err, err_len, std::string("attribute ") + name + " is longer than " +
                                           std::to_string(value_len - 1) + " bytes");
            return BEAMRAD_OIIO_BAD_ARGUMENT;
        }
        std::memcpy(value, text.data(), text.size());
        value[text.size()] = '\0';
        *found = 1;
        return BEAMRAD_OIIO_OK;
    });
}

extern "C" void beamrad_oiio_close(BeamradImageInput* handle) {
    try {
        if (handle != nullptr) {
            handle->input->close();
        }
        delete handle;
    } catch (...) {
        // Nothing useful to report from a destructor-like call; never unwind into Rust.
    }
}

extern "C" int beamrad_oiio_version(char* buf, size_t buf_len) {
    return guarded(buf, buf_len, [&]() -> int {
        int v = OIIO::openimageio_version();
        copy_message(buf, buf_len,
                  std::to_string(v / 10000) + "." + std::to_string((v / 100) % 100) + "." +
                      std::to_string(v % 100));
        return BEAMRAD_OIIO_OK;
    });
}
