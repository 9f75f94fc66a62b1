/* A C host process for tests/capi.rs: what a host's own process sees of the library (exit
 * status, stdout, stderr) when the library runs out of memory, panics, or renders tiles.
 *
 *   capi_host prepare SCENE [KEY VALUE]...  loads SCENE with the overrides and prepares it
 *   capi_host panic [log]                   beamrad_debug_panic, with a log callback that
 *                                           prints "log <level> <message>" when "log" is given
 *   capi_host render OUT WINDOW SCENE [KEY VALUE]...
 *                                           renders the window ("full" or "x0,y0,x1,y1") of
 *                                           the prepared scene to the image file OUT
 *
 * With CAPI_HOST_MAPS=FILE in the environment, prepare also writes the maps file FILE
 * (beamrad_prepared_write_maps) and render prepares from it (beamrad_prepared_new_from_maps).
 *
 * Prints "<mode> <error code> <last error message>" (and the log lines), and exits 0
 * whatever the library returned: a non-zero exit or a signal means the host itself did not
 * survive. */
#include <beamrad.h>

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int report(const char* mode, beamrad_error e) {
  printf("%s %d %s\n", mode, (int)e, beamrad_last_error_message());
  return 0;
}

/* Loads argv[first] with the overrides that follow it (KEY VALUE pairs) and prepares it;
 * reports and returns NULL on failure. */
static beamrad_prepared* load_and_prepare(int argc, char** argv, int first,
                                          const char* maps_from) {
  const size_t overrides = (size_t)(argc - first - 1) / 2;
  const char** keys = malloc((overrides + 1) * sizeof *keys);
  const char** values = malloc((overrides + 1) * sizeof *values);
  beamrad_scene* scene = NULL;
  beamrad_prepared* prepared = NULL;
  beamrad_error e;
  size_t i;
  if (!keys || !values) exit(1);
  for (i = 0; i < overrides; ++i) {
    keys[i] = argv[first + 1 + 2 * i];
    values[i] = argv[first + 2 + 2 * i];
  }
  e = beamrad_scene_load(argv[first], keys, values, overrides, &scene);
  free(keys);
  free(values);
  if (e != BEAMRAD_OK) {
    report("load", e);
    return NULL;
  }
  e = maps_from ? beamrad_prepared_new_from_maps(scene, maps_from, 0, NULL, NULL, &prepared)
                : beamrad_prepared_new(scene, 0, NULL, NULL, &prepared);
  /* Before the release, which records its own (successful) outcome as the last error. */
  if (e != BEAMRAD_OK) report("prepare", e);
  beamrad_scene_release(scene);
  return prepared;
}

static int prepare(int argc, char** argv) {
  beamrad_prepared* prepared = load_and_prepare(argc, argv, 2, NULL);
  const char* maps = getenv("CAPI_HOST_MAPS");
  if (prepared) {
    report("prepare", maps ? beamrad_prepared_write_maps(prepared, maps) : BEAMRAD_OK);
    beamrad_prepared_release(prepared);
  }
  return 0;
}

/* capi_host render OUT WINDOW SCENE [KEY VALUE]...: WINDOW is "full" (beamrad_prepared_render)
 * or "x0,y0,x1,y1" (beamrad_prepared_render_region); the pixels go to OUT. */
static int render(int argc, char** argv) {
  unsigned x0 = 0, y0 = 0, x1 = 0, y1 = 0;
  const int full = strcmp(argv[3], "full") == 0;
  beamrad_prepared* prepared;
  float* rgb;
  size_t count;
  beamrad_error e;
  if (!full && sscanf(argv[3], "%u,%u,%u,%u", &x0, &y0, &x1, &y1) != 4) return 2;
  prepared = load_and_prepare(argc, argv, 4, getenv("CAPI_HOST_MAPS"));
  if (!prepared) return 0;
  if (full) {
    uint32_t w, h;
    beamrad_prepared_get_image_size(prepared, &w, &h);
    x1 = w;
    y1 = h;
  }
  count = (size_t)(x1 - x0) * (y1 - y0) * 3;
  rgb = malloc(count * sizeof *rgb);
  if (!rgb) return 1;
  e = full ? beamrad_prepared_render(prepared, rgb, count, NULL, NULL)
           : beamrad_prepared_render_region(prepared, x0, y0, x1, y1, rgb, count, NULL, NULL);
  if (e == BEAMRAD_OK) e = beamrad_image_write(argv[2], rgb, count, x1 - x0, y1 - y0);
  report("render", e);
  free(rgb);
  beamrad_prepared_release(prepared);
  return 0;
}

static void print_log(void* user, beamrad_log_level level, const char* message) {
  /* One line per message: the backtrace's newlines as " | ". */
  const char* c;
  printf("%s %d ", (const char*)user, (int)level);
  for (c = message; *c; ++c) {
    if (*c == '\n')
      fputs(" | ", stdout);
    else
      putchar(*c);
  }
  putchar('\n');
}

static int panic(int argc, char** argv) {
  uint32_t major, minor, patch;
  if (argc > 2 && strcmp(argv[2], "log") == 0)
    beamrad_set_log_callback(print_log, (void*)"log");
  report("panic", beamrad_debug_panic());
  /* The process lives on and the library still works. */
  return report("version", beamrad_version(&major, &minor, &patch));
}

int main(int argc, char** argv) {
  if (argc >= 3 && strcmp(argv[1], "prepare") == 0) return prepare(argc, argv);
  if (argc >= 2 && strcmp(argv[1], "panic") == 0) return panic(argc, argv);
  if (argc >= 5 && strcmp(argv[1], "render") == 0) return render(argc, argv);
  fprintf(stderr,
          "usage: capi_host prepare SCENE [KEY VALUE]... | panic [log] |\n"
          "       render OUT full|x0,y0,x1,y1 SCENE [KEY VALUE]...\n");
  return 2;
}
