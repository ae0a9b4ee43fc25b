/* The C-variadic functions of the test host's suites (ofxParam.h paramGetValue & co,
 * ofxMessage.h message & setPersistentMessage). Stable Rust can call C variadic
 * functions but not define them, so these forward to plain Rust callbacks. */
#include <stdarg.h>
#include <stdio.h>

typedef int (*components_fn)(void *param, int *kind);
typedef int (*get_fn)(void *param, void **ptrs, int n);
typedef int (*message_fn)(void *handle, const char *type, const char *id, const char *text, int persistent);

static components_fn g_components;
static get_fn g_get;
static message_fn g_message;

void shim_register(components_fn c, get_fn g, message_fn m) {
  g_components = c;
  g_get = g;
  g_message = m;
}

static int get(void *param, va_list ap) {
  int kind = 0;
  int n = g_components(param, &kind);
  void *p[4];
  int i;
  if (n < 1 || n > 4) return 3; /* kOfxStatErrUnknown */
  for (i = 0; i < n; i++) p[i] = va_arg(ap, void *);
  return g_get(param, p, n);
}

int shim_param_get_value(void *param, ...) {
  va_list ap;
  int s;
  va_start(ap, param);
  s = get(param, ap);
  va_end(ap);
  return s;
}

int shim_param_get_value_at_time(void *param, double time, ...) {
  va_list ap;
  int s;
  (void)time;
  va_start(ap, time);
  s = get(param, ap);
  va_end(ap);
  return s;
}

int shim_unsupported_1(void *param, ...) { (void)param; return 5; /* kOfxStatErrUnsupported */ }
int shim_unsupported_t(void *param, double t, ...) { (void)param; (void)t; return 5; }
int shim_unsupported_tt(void *param, double t1, double t2, ...) { (void)param; (void)t1; (void)t2; return 5; }

static int message(void *h, const char *type, const char *id, int persistent, const char *fmt, va_list ap) {
  char buf[4096];
  vsnprintf(buf, sizeof buf, fmt, ap);
  return g_message(h, type, id, buf, persistent);
}

int shim_message(void *h, const char *type, const char *id, const char *fmt, ...) {
  va_list ap;
  int s;
  va_start(ap, fmt);
  s = message(h, type, id, 0, fmt, ap);
  va_end(ap);
  return s;
}

int shim_persistent_message(void *h, const char *type, const char *id, const char *fmt, ...) {
  va_list ap;
  int s;
  va_start(ap, fmt);
  s = message(h, type, id, 1, fmt, ap);
  va_end(ap);
  return s;
}
