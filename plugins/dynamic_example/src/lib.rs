//! An mtpilco system plugin loaded at run time: a cart of mass m on a rail with viscous
//! friction, pushed by a force, state [position, velocity], integrated exactly over each
//! control period (zero-order hold), the start position drawn from the seed.
//!
//! It does not depend on mtpilco: it exports `mtpilco_system_v1` and lays out the v1 table as
//! the documentation of `mtpilco_core::plugin::dynamic::SystemTableV1` says, as a plugin in C would.
//! Build: `cargo build --release -p mtpilco-dynamic-example`; the library is
//! `target/release/libmtpilco_dynamic_example.so` (`.dylib`, `.dll` elsewhere).
#![allow(unsafe_code)]

use std::ffi::{CStr, c_char, c_void};

/// The v1 function table (the layout mtpilco reads).
#[repr(C)]
pub struct SystemTableV1 {
    api_version: u32,
    name: *const c_char,
    state_dim: usize,
    control_dim: usize,
    dt: f64,
    u_max: *const f64,
    create: Option<extern "C" fn(*const c_char, *mut c_char, usize) -> *mut c_void>,
    destroy: Option<extern "C" fn(*mut c_void)>,
    reset: Option<extern "C" fn(*mut c_void, u64, *mut f64) -> i32>,
    step: Option<extern "C" fn(*mut c_void, *const f64, *mut f64) -> i32>,
}

// SAFETY: the table is immutable and its pointers point to statics.
unsafe impl Sync for SystemTableV1 {}

/// The cart's settings, from the JSON config; unknown fields are refused.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Config {
    /// Mass (kg).
    #[serde(default = "one")]
    mass: f64,
    /// Viscous friction (N s/m).
    #[serde(default = "half")]
    friction: f64,
    /// Standard deviation of the start position (m).
    #[serde(default)]
    start_std: f64,
}

fn one() -> f64 {
    1.0
}
fn half() -> f64 {
    0.5
}

struct Cart {
    config: Config,
    x: [f64; 2],
}

const DT: f64 = 0.1;
static U_MAX: [f64; 1] = [2.0];

/// Writes `msg` into the caller's buffer, NUL-terminated, truncated to fit.
fn write_error(msg: &str, err: *mut c_char, len: usize) {
    if err.is_null() || len == 0 {
        return;
    }
    let n = msg.len().min(len - 1);
    // SAFETY: the caller gave a buffer of `len` bytes; n + 1 ≤ len.
    unsafe {
        std::ptr::copy_nonoverlapping(msg.as_ptr().cast::<c_char>(), err, n);
        *err.add(n) = 0;
    }
}

extern "C" fn create(config: *const c_char, err: *mut c_char, len: usize) -> *mut c_void {
    // SAFETY: mtpilco passes a NUL-terminated string.
    let text = unsafe { CStr::from_ptr(config) }.to_string_lossy();
    let config: Config = match serde_json::from_str(&text) {
        Ok(c) => c,
        Err(e) => {
            write_error(&e.to_string(), err, len);
            return std::ptr::null_mut();
        }
    };
    if !(config.mass > 0.0 && config.friction >= 0.0 && config.start_std >= 0.0) {
        write_error("mass must be > 0, friction and start_std ≥ 0", err, len);
        return std::ptr::null_mut();
    }
    Box::into_raw(Box::new(Cart { config, x: [0.0; 2] })).cast()
}

extern "C" fn destroy(instance: *mut c_void) {
    if !instance.is_null() {
        // SAFETY: made by `create` with Box::into_raw, destroyed once.
        drop(unsafe { Box::from_raw(instance.cast::<Cart>()) });
    }
}

/// A standard normal number from a seed (splitmix64, then Box–Muller).
fn normal(seed: u64) -> f64 {
    let mix = |mut z: u64| {
        z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    };
    let a = mix(seed);
    let u1 = ((a >> 11) as f64 / (1u64 << 53) as f64).max(f64::MIN_POSITIVE);
    let u2 = (mix(a) >> 11) as f64 / (1u64 << 53) as f64;
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

extern "C" fn reset(instance: *mut c_void, seed: u64, x0: *mut f64) -> i32 {
    // SAFETY: `instance` comes from `create`; `x0` holds 2 values.
    let (cart, out) = unsafe { (&mut *instance.cast::<Cart>(), std::slice::from_raw_parts_mut(x0, 2)) };
    cart.x = [cart.config.start_std * normal(seed), 0.0];
    out.copy_from_slice(&cart.x);
    0
}

/// One period of m v̇ = u − b v under a constant force, solved exactly.
extern "C" fn step(instance: *mut c_void, u: *const f64, x: *mut f64) -> i32 {
    // SAFETY: `instance` comes from `create`; `u` holds 1 value and `x` 2.
    let (cart, u, out) = unsafe { (&mut *instance.cast::<Cart>(), *u, std::slice::from_raw_parts_mut(x, 2)) };
    let (m, b) = (cart.config.mass, cart.config.friction);
    let [p, v] = cart.x;
    let (p1, v1) = if b > 0.0 {
        let (k, v_inf) = (b / m, u / b);
        let e = (-k * DT).exp();
        (p + v_inf * DT + (v - v_inf) * (1.0 - e) / k, v_inf + (v - v_inf) * e)
    } else {
        (p + v * DT + 0.5 * u / m * DT * DT, v + u / m * DT)
    };
    cart.x = [p1, v1];
    out.copy_from_slice(&cart.x);
    0
}

static TABLE: SystemTableV1 = SystemTableV1 {
    api_version: 1,
    name: c"cart-on-rail".as_ptr(),
    state_dim: 2,
    control_dim: 1,
    dt: DT,
    u_max: U_MAX.as_ptr(),
    create: Some(create),
    destroy: Some(destroy),
    reset: Some(reset),
    step: Some(step),
};

/// A table with a null function, as a careless C plugin might hand out.
static NULL_STEP: SystemTableV1 = SystemTableV1 { step: None, ..TABLE };

/// The start of a table of a later API version, shorter than version 1's: a loader must read
/// the version alone before anything else.
#[repr(C)]
pub struct VersionOnly {
    api_version: u32,
}
static VERSION_2: VersionOnly = VersionOnly { api_version: 2 };

/// The entry point mtpilco looks up. `MTPILCO_EXAMPLE_TABLE=null-step` or `version-2` hands
/// out one of the broken tables above instead, so that the loader's refusals are tested.
#[unsafe(no_mangle)]
pub extern "C" fn mtpilco_system_v1() -> *const SystemTableV1 {
    match std::env::var("MTPILCO_EXAMPLE_TABLE").as_deref() {
        Ok("null-step") => &NULL_STEP,
        Ok("version-2") => (&raw const VERSION_2).cast(),
        _ => &TABLE,
    }
}
