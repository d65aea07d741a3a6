// Electromagnet actuator plugin for the Quanser MAGLEV twin.
//
// Coil (activation, actdim = 1, integrated by MuJoCo):
//     L_c · dI/dt = V − (R_c + R_s) · I                  (reference: docs/plant.md)
// Force on the ball, toward the magnet (paper eq. 27):
//     F = K_m · I² / (2 · x_eff²),   x_eff = max(x_b, x_min)
//
// ctrl is the coil voltage V [V] (the amplifier's rail is the actuator's ctrlrange).
// act is the coil current I [A].  x_b is the actuator length [m]: the model must put the
// ball on a slide joint whose position is the air gap, positive downward (gear 1), so the
// plugin writes actuator_force = −F (the force points up, against the joint axis).
//
// Regularisation: below x_min the inverse-square law is held at its value at x_min.  The
// real core saturates long before x → 0, and the held value keeps the force finite (no inf,
// no NaN) when the ball touches or, through soft contact, slightly penetrates the magnet face.
//
// Every constant is read from the instance's <config> once, in init; a missing or non-positive
// value warns, naming the attribute, and init returns -1, which fails the load (as MuJoCo's
// own pid.cc does: mju_error would not return, and would leak the half-built config).  The plugin keeps no state of its own: the
// current lives in mjData.act, so copying or resetting mjData copies or resets the plant.
// plugin_data only caches the parsed config (built by init from the model, never mutated).

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <mujoco/mujoco.h>

#define EM_NAME "maglev.electromagnet"

enum { EM_KM, EM_L, EM_RC, EM_RS, EM_MIN_GAP, EM_NATTR };

static const char* const em_attributes[EM_NATTR] = {
  "Km",       // force constant [N·m²/A²]
  "L",        // coil inductance [H]
  "Rc",       // coil resistance [Ω]
  "Rs",       // current-sense resistance [Ω], in series with the coil
  "min_gap",  // gap below which the force is held constant [m]
};

typedef struct {
  double km, inductance, resistance, min_gap;  // resistance = Rc + Rs
  int first, last;  // the instance's actuators lie in ids [first, last] (a model of many instances: O(1) each)
} EmConfig;

// one config per instance; allocated in init, freed in destroy
static int em_read_config(const mjModel* m, int instance, EmConfig* cfg) {
  double value[EM_NATTR];
  for (int i = 0; i < EM_NATTR; i++) {
    const char* text = mj_getPluginConfig(m, instance, em_attributes[i]);
    if (!text || !text[0]) {
      mju_warning(EM_NAME ": missing config attribute '%s'", em_attributes[i]);
      return -1;
    }
    char* end = NULL;
    value[i] = strtod(text, &end);
    while (end && *end == ' ') end++;
    if (end == text || (end && *end) || !isfinite(value[i]) || value[i] <= 0) {
      mju_warning(EM_NAME ": config attribute '%s' = '%s' must be a finite number > 0",
                  em_attributes[i], text);
      return -1;
    }
  }
  cfg->km = value[EM_KM];
  cfg->inductance = value[EM_L];
  cfg->resistance = value[EM_RC] + value[EM_RS];
  cfg->min_gap = value[EM_MIN_GAP];
  return 0;
}

static int em_nstate(const mjModel* m, int instance) {
  (void)m; (void)instance;
  return 0;
}

static int em_check_actuators(const mjModel* m, int instance, EmConfig* cfg) {
  int count = 0;
  for (int id = 0; id < m->nu; id++) {
    if (m->actuator_plugin[id] != instance) continue;
    if (count == 0) cfg->first = id;
    cfg->last = id;
    count++;
    if (m->actuator_actnum[id] != 1) {
      mju_warning(EM_NAME ": actuator %d needs actdim=\"1\" (the coil current), got %d", id,
                  m->actuator_actnum[id]);
      return -1;
    }
  }
  if (count == 0) {
    mju_warning(EM_NAME ": instance %d drives no actuator", instance);
    return -1;
  }
  return 0;
}

static int em_init(const mjModel* m, mjData* d, int instance) {
  EmConfig* cfg = (EmConfig*)malloc(sizeof(EmConfig));
  if (!cfg) return -1;
  if (em_read_config(m, instance, cfg) != 0 || em_check_actuators(m, instance, cfg) != 0) {
    free(cfg);
    return -1;
  }
  d->plugin_data[instance] = (uintptr_t)cfg;
  return 0;
}

static void em_destroy(mjData* d, int instance) {
  free((void*)d->plugin_data[instance]);
  d->plugin_data[instance] = 0;
}

static void em_reset(const mjModel* m, mjtNum* plugin_state, void* plugin_data, int instance) {
  (void)m; (void)plugin_state; (void)plugin_data; (void)instance;
}

// F = Km·I²/(2·x_eff²), x_eff = max(x, x_min)   (paper eq. 27, regularised)
static mjtNum em_force(const EmConfig* cfg, mjtNum current, mjtNum gap) {
  mjtNum x = gap > cfg->min_gap ? gap : cfg->min_gap;
  return cfg->km * current * current / (2 * x * x);
}

static void em_compute(const mjModel* m, mjData* d, int instance, int capability_bit) {
  (void)capability_bit;
  const EmConfig* cfg = (const EmConfig*)d->plugin_data[instance];
  for (int id = cfg->first; id <= cfg->last; id++) {
    if (m->actuator_plugin[id] != instance) continue;
    mjtNum current = d->act[m->actuator_actadr[id]];
    d->actuator_force[id] = -em_force(cfg, current, d->actuator_length[id]);
  }
}

// dI/dt = (V − R·I)/L, with V = ctrl clamped to ctrlrange (the amplifier's rail)
static void em_act_dot(const mjModel* m, mjData* d, int instance) {
  const EmConfig* cfg = (const EmConfig*)d->plugin_data[instance];
  for (int id = cfg->first; id <= cfg->last; id++) {
    if (m->actuator_plugin[id] != instance) continue;
    mjtNum voltage = d->ctrl[id];
    if (m->actuator_ctrllimited[id]) {
      voltage = mju_clip(voltage, m->actuator_ctrlrange[2*id], m->actuator_ctrlrange[2*id + 1]);
    }
    int adr = m->actuator_actadr[id];
    d->act_dot[adr] = (voltage - cfg->resistance * d->act[adr]) / cfg->inductance;
  }
}

mjPLUGIN_LIB_INIT(maglev_electromagnet) {
  mjpPlugin plugin;
  mjp_defaultPlugin(&plugin);
  plugin.name = EM_NAME;
  plugin.capabilityflags = mjPLUGIN_ACTUATOR;
  plugin.nattribute = EM_NATTR;
  plugin.attributes = em_attributes;
  plugin.nstate = em_nstate;
  plugin.init = em_init;
  plugin.destroy = em_destroy;
  plugin.reset = em_reset;
  plugin.compute = em_compute;
  plugin.actuator_act_dot = em_act_dot;
  mjp_registerPlugin(&plugin);
}
