// Electromagnet actuator plugin for the Quanser MAGLEV twin.
//
// The ideal plant (Quanser's and the paper's; every term of the ladder below off):
//     coil (activation 0, integrated by MuJoCo):  L_c · dI/dt = V − (R_c + R_s) · I
//     force on the ball, toward the magnet (paper eq. 27):  F = K_m · I² / (2 · x_e²),  x_e = max(x_b, x_min)
//
// The ladder: optional terms a real electromagnet has (docs/plant.md gives each one's source),
// each off at its default, when the code takes the ideal law's own arithmetic (bit for bit):
//     force:   F = K_m(I_f) · I_f² / (2·x_e²) · (x_r/x_e)^(n − 2),   x_e = max(x_b + x_0, x_min)
//              K_m(I) = K_m/(1 + β·I²)                                   (saturation of the core)
//     coil:    L(x)·dI/dt = V − (R_c + Ṙ_c·t + R_s)·I − I·L'(x)·ẋ_b,   L(x) = L_0 + L_1/(1 + x/a)
//              (a gap-dependent inductance and its motional back-EMF; a resistance that drifts as
//              the coil warms)
//     eddy:    I_f = I + e,   τ_e·de/dt = −e − τ_e·dI/dt  (τ_e·dI_f/dt = I − I_f: the force follows
//              the coil's current through the core's eddy currents with a lag τ_e)
// with x_0 = 0, n = 2, β = 0, L_1 = 0, Ṙ_c = 0 and τ_e = 0 the ideal plant.  The eddy lag needs a
// second activation, e (actdim = 2); it is the lag's deficit I_f − I, not I_f, so that an
// activation reset to zero is the lag at rest whatever the current.
//
// ctrl is the coil voltage V [V] (the amplifier's rail is the actuator's ctrlrange).
// act[0] is the coil current I [A] (act[1], with actdim = 2, the eddy deficit e [A]).  x_b is the
// actuator length [m]: the model must put the ball on a slide joint whose position is the air
// gap, positive downward (gear 1), so the plugin writes actuator_force = −F (the force points up,
// against the joint axis), and ẋ_b is the actuator velocity.
//
// Regularisation: below x_min the inverse-square law is held at its value at x_min.  The
// real core saturates long before x → 0, and the held value keeps the force finite (no inf,
// no NaN) when the ball touches or, through soft contact, slightly penetrates the magnet face.
// L(x) is taken at max(x_b, 0).
//
// Every constant is read from the instance's <config> once, in init; a missing required or an
// out-of-range value warns, naming the attribute, and init returns -1, which fails the load (as
// MuJoCo's own pid.cc does: mju_error would not return, and would leak the half-built config).
// A ladder attribute left out takes its default (off).  The plugin keeps no state of its own:
// the current lives in mjData.act, so copying or resetting mjData copies or resets the plant.
// plugin_data only caches the parsed config (built by init from the model, never mutated).

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <mujoco/mujoco.h>

#define EM_NAME "maglev.electromagnet"

enum {
  EM_KM, EM_L, EM_RC, EM_RS, EM_MIN_GAP,  // required
  EM_X0, EM_EXPONENT, EM_REF_GAP, EM_KM_SAT, EM_L1, EM_L_GAP, EM_EDDY_TAU, EM_RC_DRIFT,  // the ladder
  EM_NATTR
};
#define EM_NREQUIRED 5

static const char* const em_attributes[EM_NATTR] = {
  "Km",        // force constant [N·m²/A²]
  "L",         // coil inductance L_0 [H]
  "Rc",        // coil resistance [Ω]
  "Rs",        // current-sense resistance [Ω], in series with the coil
  "min_gap",   // gap below which the force is held constant [m]
  "x0",        // the force law's gap offset x_0 [m]                          (default 0)
  "exponent",  // the force law's exponent n                                 (default 2)
  "ref_gap",   // x_r, the gap at which K_m holds when n ≠ 2 [m]             (default 0.009)
  "Km_sat",    // β of K_m(I) = K_m/(1 + β·I²) [1/A²]                         (default 0)
  "L1",        // L_1 of L(x) = L_0 + L_1/(1 + x/a) [H]                       (default 0)
  "L_gap",     // a of L(x) [m]                                               (default 0.005)
  "eddy_tau",  // τ_e, the eddy-current lag of the force [s]                  (default 0)
  "Rc_drift",  // Ṙ_c, the coil resistance's drift [Ω/s]                       (default 0)
};

// the ladder's defaults (off), and each attribute's range
enum { EM_POSITIVE, EM_NON_NEGATIVE, EM_ANY };
static const double em_default[EM_NATTR] = {0, 0, 0, 0, 0, 0.0, 2.0, 0.009, 0.0, 0.0, 0.005, 0.0, 0.0};
static const int em_range[EM_NATTR] = {
  EM_POSITIVE, EM_POSITIVE, EM_POSITIVE, EM_POSITIVE, EM_POSITIVE,
  EM_ANY, EM_POSITIVE, EM_POSITIVE, EM_NON_NEGATIVE, EM_NON_NEGATIVE, EM_POSITIVE, EM_NON_NEGATIVE, EM_ANY,
};
static const char* const em_range_text[] = {"> 0", ">= 0", ""};

typedef struct {
  double km, inductance, resistance, min_gap;  // resistance = Rc + Rs
  double x0, exponent, ref_gap, km_sat, l1, l_gap, eddy_tau, rc_drift;
  int power;     // exponent ≠ 2
  int inductor;  // L_1 ≠ 0
  int first, last;  // the instance's actuators lie in ids [first, last] (a model of many instances: O(1) each)
} EmConfig;

// one config per instance; allocated in init, freed in destroy
static int em_read_config(const mjModel* m, int instance, EmConfig* cfg) {
  double value[EM_NATTR];
  for (int i = 0; i < EM_NATTR; i++) {
    const char* text = mj_getPluginConfig(m, instance, em_attributes[i]);
    if (!text || !text[0]) {
      if (i >= EM_NREQUIRED) {
        value[i] = em_default[i];
        continue;
      }
      mju_warning(EM_NAME ": missing config attribute '%s'", em_attributes[i]);
      return -1;
    }
    char* end = NULL;
    value[i] = strtod(text, &end);
    while (end && *end == ' ') end++;
    int in_range = em_range[i] == EM_ANY || (em_range[i] == EM_NON_NEGATIVE ? value[i] >= 0 : value[i] > 0);
    if (end == text || (end && *end) || !isfinite(value[i]) || !in_range) {
      mju_warning(EM_NAME ": config attribute '%s' = '%s' must be a finite number %s", em_attributes[i], text,
                  em_range_text[em_range[i]]);
      return -1;
    }
  }
  cfg->km = value[EM_KM];
  cfg->inductance = value[EM_L];
  cfg->resistance = value[EM_RC] + value[EM_RS];
  cfg->min_gap = value[EM_MIN_GAP];
  cfg->x0 = value[EM_X0];
  cfg->exponent = value[EM_EXPONENT];
  cfg->ref_gap = value[EM_REF_GAP];
  cfg->km_sat = value[EM_KM_SAT];
  cfg->l1 = value[EM_L1];
  cfg->l_gap = value[EM_L_GAP];
  cfg->eddy_tau = value[EM_EDDY_TAU];
  cfg->rc_drift = value[EM_RC_DRIFT];
  cfg->power = cfg->exponent != 2.0;
  cfg->inductor = cfg->l1 != 0.0;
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
    int actnum = m->actuator_actnum[id];
    if (actnum != 1 && actnum != 2) {
      mju_warning(EM_NAME ": actuator %d needs actdim=\"1\" (the coil current) or \"2\" (and the eddy "
                  "lag), got %d", id, actnum);
      return -1;
    }
    if (cfg->eddy_tau > 0 && actnum != 2) {
      mju_warning(EM_NAME ": actuator %d: eddy_tau > 0 needs actdim=\"2\" (the eddy lag's state), got %d",
                  id, actnum);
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

// F = Km(I)·I²/(2·x_e²)·(x_r/x_e)^(n−2), x_e = max(x + x_0, x_min), Km(I) = Km/(1 + β·I²)
// (paper eq. 27, regularised; the ideal law's arithmetic when every term is off)
static mjtNum em_force(const EmConfig* cfg, mjtNum current, mjtNum gap) {
  if (cfg->x0 != 0) gap += cfg->x0;
  mjtNum x = gap > cfg->min_gap ? gap : cfg->min_gap;
  mjtNum force = cfg->km * current * current / (2 * x * x);
  if (cfg->power) force *= pow(cfg->ref_gap / x, cfg->exponent - 2);
  if (cfg->km_sat != 0) force /= 1 + cfg->km_sat * current * current;
  return force;
}

// the current the force sees: I, or I + e behind the eddy lag
static mjtNum em_force_current(const mjModel* m, const mjData* d, int id) {
  int adr = m->actuator_actadr[id];
  mjtNum current = d->act[adr];
  if (m->actuator_actnum[id] == 2) current += d->act[adr + 1];
  return current;
}

static void em_compute(const mjModel* m, mjData* d, int instance, int capability_bit) {
  (void)capability_bit;
  const EmConfig* cfg = (const EmConfig*)d->plugin_data[instance];
  for (int id = cfg->first; id <= cfg->last; id++) {
    if (m->actuator_plugin[id] != instance) continue;
    d->actuator_force[id] = -em_force(cfg, em_force_current(m, d, id), d->actuator_length[id]);
  }
}

// dI/dt = (V − R·I)/L, with V = ctrl clamped to ctrlrange (the amplifier's rail); with the ladder,
// dI/dt = (V − (R + Ṙ_c·t)·I − I·L'(x)·ẋ)/L(x), and de/dt = −e/τ_e − dI/dt
static void em_act_dot(const mjModel* m, mjData* d, int instance) {
  const EmConfig* cfg = (const EmConfig*)d->plugin_data[instance];
  for (int id = cfg->first; id <= cfg->last; id++) {
    if (m->actuator_plugin[id] != instance) continue;
    mjtNum voltage = d->ctrl[id];
    if (m->actuator_ctrllimited[id]) {
      voltage = mju_clip(voltage, m->actuator_ctrlrange[2*id], m->actuator_ctrlrange[2*id + 1]);
    }
    int adr = m->actuator_actadr[id];
    mjtNum current = d->act[adr];
    mjtNum resistance = cfg->resistance;
    if (cfg->rc_drift != 0) resistance += cfg->rc_drift * d->time;
    mjtNum di_dt;
    if (cfg->inductor) {
      mjtNum x = d->actuator_length[id] > 0 ? d->actuator_length[id] : 0;
      mjtNum s = 1 + x / cfg->l_gap;
      mjtNum inductance = cfg->inductance + cfg->l1 / s;
      mjtNum slope = d->actuator_length[id] > 0 ? -cfg->l1 / (cfg->l_gap * s * s) : 0;  // dL/dx [H/m]
      di_dt = (voltage - resistance * current - current * slope * d->actuator_velocity[id]) / inductance;
    } else {
      di_dt = (voltage - resistance * current) / cfg->inductance;
    }
    d->act_dot[adr] = di_dt;
    if (m->actuator_actnum[id] == 2) {
      d->act_dot[adr + 1] = cfg->eddy_tau > 0 ? -d->act[adr + 1] / cfg->eddy_tau - di_dt : 0;
    }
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
