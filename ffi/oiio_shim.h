/* beamrad's OpenImageIO shim: a handful of C functions on plain types.
 *
 * Rules, stated once:
 *  - No C++ exception ever leaves these functions; every failure becomes a non-zero return
 *    status plus a NUL-terminated message in the caller's `err` buffer (truncated to `err_len`,
 *    untouched when `err` is NULL or `err_len` is 0).
 *  - Pixels are row-major, top-left first, RGB interleaved, 3 values per pixel.
 *  - The file format is chosen by OpenImageIO from the path's extension. (OIIO 2.4 reads
 *    PFM but has no PFM writer; beamrad writes PFM in Rust.)
 *  - Functions are thread-safe for distinct handles; one handle must not be used from two
 *    threads at once.
 */
#ifndef BEAMRAD_OIIO_SHIM_H
#define BEAMRAD_OIIO_SHIM_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Status codes. */
#define BEAMRAD_OIIO_OK 0
#define BEAMRAD_OIIO_ERROR 1       /* OpenImageIO reported an error (message in err) */
#define BEAMRAD_OIIO_BAD_ARGUMENT 2 /* null pointer, zero size, buffer too small, ... */

/* On-disk pixel type for beamrad_oiio_write_rgb_f32. */
#define BEAMRAD_OIIO_PIXEL_FLOAT 0 /* 32-bit float (EXR, PFM, HDR) */
#define BEAMRAD_OIIO_PIXEL_HALF 1  /* 16-bit float (EXR) */

/* Where an image's pixels lie in the full image they belong to: OpenEXR's data window
 * (x, y, width, height) inside its display window (full_*). A whole image has x = y = full_x =
 * full_y = 0 and the same sizes. Formats without windows read back as a whole image. */
typedef struct BeamradImageWindow {
    int32_t x;
    int32_t y;
    uint32_t width;
    uint32_t height;
    int32_t full_x;
    int32_t full_y;
    uint32_t full_width;
    uint32_t full_height;
} BeamradImageWindow;

/* Writes `window->width * window->height` RGB float pixels with that window and
 * `attribute_count` string attributes (`names[i]` = `values[i]`, both NUL-terminated), for the
 * formats that hold them (EXR; others drop them). `pixel_type` is BEAMRAD_OIIO_PIXEL_*. */
int beamrad_oiio_write_rgb_f32(const char* path, const BeamradImageWindow* window,
                               const float* rgb, int pixel_type, const char* const* names,
                               const char* const* values, size_t attribute_count, char* err,
                               size_t err_len);

/* Writes `width * height` RGB 8-bit pixels (PNG, JPEG). The caller has already applied the
 * display transfer function (sRGB) and quantised: bytes are stored as given. */
int beamrad_oiio_write_rgb_u8(const char* path, uint32_t width, uint32_t height,
                              const uint8_t* rgb, char* err, size_t err_len);

/* An image opened for reading. */
typedef struct BeamradImageInput BeamradImageInput;

/* Opens `path` and reports the size of its first subimage and its channel count.
 * On success `*out` owns the file and must be given to beamrad_oiio_close. */
int beamrad_oiio_open(const char* path, BeamradImageInput** out, uint32_t* width,
                      uint32_t* height, uint32_t* channels, char* err, size_t err_len);

/* Reads the opened image as RGB floats into `rgb`, which holds `capacity` floats
 * (at least width * height * 3). One channel is replicated to grey; with two channels the
 * first is grey and the second (alpha) is dropped; channels past the third are dropped.
 * Integer formats come back as [0, 1] with no transfer function undone. */
int beamrad_oiio_read_rgb(BeamradImageInput* input, float* rgb, size_t capacity, char* err,
                          size_t err_len);

/* The opened image's data and display windows. */
int beamrad_oiio_window(BeamradImageInput* input, BeamradImageWindow* window, char* err,
                        size_t err_len);

/* The opened image's string attribute `name` into `value` (NUL-terminated, `value_len` bytes
 * including the NUL); `*found` is 0 when the image has no string attribute of that name. A value
 * that does not fit is BEAMRAD_OIIO_BAD_ARGUMENT. */
int beamrad_oiio_string_attribute(BeamradImageInput* input, const char* name, char* value,
                                  size_t value_len, int* found, char* err, size_t err_len);

/* Closes an image from beamrad_oiio_open. NULL is allowed. */
void beamrad_oiio_close(BeamradImageInput* input);

/* The OpenImageIO version linked at run time, e.g. "2.4.7", into `buf`. */
int beamrad_oiio_version(char* buf, size_t buf_len);

#ifdef __cplusplus
}
#endif

#endif
