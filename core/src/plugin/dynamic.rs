//! Systems loaded at run time from a shared library (libloading). Rust has no stable ABI, so
//! the library exports one C function, `mtpilco_system_v2` (or, from libraries built before
//! it, `mtpilco_system_v1`), that returns a table of C functions and plain numbers
//! ([`SystemTableV2`], [`SystemTableV1`]); its `api_version` is checked before anything else
//! is used, and a v2 table says its own size, so that later versions can append fields a
//! v2 loader ignores. A hardware driver written in C, C++ or a separately compiled Rust
//! crate plugs in this way; `plugins/dynamic_example` is one.
//!
//! The adapter [`DynamicSystem`] implements [`System`]: it resets the plugin with a seed drawn
//! from the session's generator, asks the controller for each command, clamps the command
//! into the plugin's declared bounds (NaN becomes 0) before the plugin sees it, and refuses a
//! non-finite state, naming the plugin and the step.
//!
//! This module holds the crate's only `unsafe` outside the SIMD kernels: loading a library
//! runs its initializers and calling through its table trusts its declared signatures. Both
//! are the contract of a plugin; every pointer the adapter passes points to a buffer of the
//! size the table declared.
#![allow(unsafe_code)]

use crate::error::{Error, Result};
use crate::system::{Controller, System, Trajectory};
use nalgebra::DVector;
use rand::RngCore;
use rand::rngs::StdRng;
use std::ffi::{CStr, CString, c_char, c_void};
use std::path::Path;
use std::sync::Arc;

/// The API version this build speaks.
pub const SYSTEM_API_VERSION: u32 = 1;

/// The symbol of a version-1 plugin: `extern "C" fn() -> *const SystemTableV1`.
pub const SYSTEM_SYMBOL: &[u8] = b"mtpilco_system_v1";

/// The version a v2 table declares.
pub const SYSTEM_API_VERSION_2: u32 = 2;

/// The symbol of a version-2 plugin: `extern "C" fn() -> *const SystemTableV2`.
pub const SYSTEM_SYMBOL_V2: &[u8] = b"mtpilco_system_v2";

/// What a plugin declares, the same in every version of the table. All functions return 0
/// on success.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct SystemFields {
    /// NUL-terminated name, static.
    pub name: *const c_char,
    pub state_dim: usize,
    pub control_dim: usize,
    /// Control period (s).
    pub dt: f64,
    /// `control_dim` bounds: every command is clamped into [−u_max, u_max] before `step`.
    pub u_max: *const f64,
    /// Creates an instance from a JSON config; on failure returns null and writes a
    /// NUL-terminated message of at most `err_len` bytes into `err`. (The functions are
    /// `Option`s, the C ABI's nullable function pointers: a table with a null one is refused
    /// at load instead of being called.)
    pub create: Option<extern "C" fn(config: *const c_char, err: *mut c_char, err_len: usize) -> *mut c_void>,
    pub destroy: Option<extern "C" fn(instance: *mut c_void)>,
    /// Starts a trial from randomness `seed`; writes the start state (`state_dim` values).
    pub reset: Option<extern "C" fn(instance: *mut c_void, seed: u64, x0: *mut f64) -> i32>,
    /// Applies `u` (`control_dim` values) for one control period; writes the next state.
    pub step: Option<extern "C" fn(instance: *mut c_void, u: *const f64, x: *mut f64) -> i32>,
}

/// The function table of a system plugin, version 1: its version, then the fields. (C lays
/// out the flat struct the same way: the fields start with a pointer, after the padding.)
#[repr(C)]
pub struct SystemTableV1 {
    /// Must equal [`SYSTEM_API_VERSION`].
    pub api_version: u32,
    pub fields: SystemFields,
}

/// The function table of a system plugin, version 2: version 1's with the table's own size
/// in what was padding, so a newer plugin's larger table still loads (its extra fields
/// unread) and a truncated one is refused.
#[repr(C)]
pub struct SystemTableV2 {
    /// Must equal [`SYSTEM_API_VERSION_2`].
    pub api_version: u32,
    /// `sizeof` the table as the plugin compiled it (bytes): at least this struct's size.
    pub table_size: u32,
    pub fields: SystemFields,
}

/// The functions of a table, checked non-null at load.
#[derive(Clone, Copy)]
struct Functions {
    create: extern "C" fn(*const c_char, *mut c_char, usize) -> *mut c_void,
    destroy: extern "C" fn(*mut c_void),
    reset: extern "C" fn(*mut c_void, u64, *mut f64) -> i32,
    step: extern "C" fn(*mut c_void, *const f64, *mut f64) -> i32,
}

// Both versions keep the fields where a flat C struct of version 1 has them.
const _: () = assert!(std::mem::offset_of!(SystemTableV1, fields) == std::mem::offset_of!(SystemTableV2, fields));

type TableFn = unsafe extern "C" fn() -> *const SystemTableV1;
type TableFnV2 = unsafe extern "C" fn() -> *const SystemTableV2;

/// The table of `library`: version 2 when exported, else version 1; checked for its version
/// and, in version 2, its size.
fn declared(library: &libloading::Library, what: &str) -> Result<SystemFields> {
    // SAFETY: the symbol's type is the documented signature of the v2 entry point.
    if let Ok(entry) = unsafe { library.get::<TableFnV2>(SYSTEM_SYMBOL_V2) } {
        // SAFETY: calling the entry point as documented.
        let table = unsafe { entry() };
        if table.is_null() {
            return Err(plugin_error(what, "mtpilco_system_v2 returned null"));
        }
        // SAFETY: non-null; every version's table starts with its u32 version and, from
        // version 2 on, its u32 size: read those alone before trusting the layout.
        let (version, size) =
            unsafe { (std::ptr::read(table.cast::<u32>()), std::ptr::read(table.cast::<u32>().add(1))) };
        if version != SYSTEM_API_VERSION_2 {
            return Err(plugin_error(
                what,
                format!("mtpilco_system_v2 speaks system API version {version}, expected {SYSTEM_API_VERSION_2}"),
            ));
        }
        let needed = std::mem::size_of::<SystemTableV2>();
        if (size as usize) < needed {
            return Err(plugin_error(
                what,
                format!("its version-2 table declares {size} bytes, a version-2 table has {needed}"),
            ));
        }
        // SAFETY: a version-2 table of at least this struct's size, by its header.
        let t = unsafe { &*table };
        return Ok(t.fields);
    }
    // SAFETY: the symbol's type is the documented signature of the v1 entry point.
    let entry: libloading::Symbol<TableFn> = unsafe { library.get(SYSTEM_SYMBOL) }
        .map_err(|e| plugin_error(what, format!("exports neither mtpilco_system_v2 nor mtpilco_system_v1: {e}")))?;
    // SAFETY: calling the entry point as documented.
    let table = unsafe { entry() };
    if table.is_null() {
        return Err(plugin_error(what, "mtpilco_system_v1 returned null"));
    }
    // SAFETY: non-null, and every version's table starts with its u32 version: read that
    // alone, since a table of another version may be shorter than this one.
    let version = unsafe { std::ptr::read(table.cast::<u32>()) };
    if version != SYSTEM_API_VERSION {
        return Err(plugin_error(
            what,
            format!("mtpilco_system_v1 speaks system API version {version}, expected {SYSTEM_API_VERSION}"),
        ));
    }
    // SAFETY: a version-1 table, by its version.
    let t = unsafe { &*table };
    Ok(t.fields)
}

/// A system plugin library, loaded and checked.
pub struct SystemPlugin {
    // The functions point into the library: it must outlive every call (it is dropped last).
    functions: Functions,
    name: String,
    state_dim: usize,
    control_dim: usize,
    dt: f64,
    u_max: Vec<f64>,
    _library: libloading::Library,
}

impl std::fmt::Debug for SystemPlugin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SystemPlugin").field("name", &self.name).field("u_max", &self.u_max).finish_non_exhaustive()
    }
}

// SAFETY: the functions and numbers are immutable, from a loaded library; an instance made
// from it is used by one thread at a time (`System` takes `&mut self`).
unsafe impl Send for SystemPlugin {}
unsafe impl Sync for SystemPlugin {}

fn plugin_error(what: impl Into<String>, reason: impl Into<String>) -> Error {
    Error::Invalid { what: what.into(), reason: reason.into() }
}

impl SystemPlugin {
    /// Loads the library at `path` and checks its table: API version, dimensions, bounds.
    pub fn load(path: &Path) -> Result<Arc<Self>> {
        let what = format!("system plugin {}", path.display());
        // SAFETY: loading runs the library's initializers; trusting them is what loading a
        // plugin means.
        let library = unsafe { libloading::Library::new(path) }.map_err(|e| plugin_error(&what, e.to_string()))?;
        let t = declared(&library, &what)?;
        let (Some(create), Some(destroy), Some(reset), Some(step)) = (t.create, t.destroy, t.reset, t.step) else {
            let missing: Vec<&str> = [
                ("create", t.create.is_none()),
                ("destroy", t.destroy.is_none()),
                ("reset", t.reset.is_none()),
                ("step", t.step.is_none()),
            ]
            .into_iter()
            .filter_map(|(n, null)| null.then_some(n))
            .collect();
            return Err(plugin_error(&what, format!("its table has null functions: {}", missing.join(", "))));
        };
        if t.state_dim == 0 || t.control_dim == 0 || !(t.dt.is_finite() && t.dt > 0.0) || t.u_max.is_null() {
            return Err(plugin_error(
                &what,
                format!(
                    "declares state_dim {}, control_dim {}, dt {}: needs positive dimensions, a positive dt and bounds",
                    t.state_dim, t.control_dim, t.dt
                ),
            ));
        }
        let name = if t.name.is_null() {
            path.display().to_string()
        } else {
            // SAFETY: a non-null name is a static NUL-terminated string by contract.
            unsafe { CStr::from_ptr(t.name) }.to_string_lossy().into_owned()
        };
        // SAFETY: `u_max` holds `control_dim` values by contract.
        let u_max = unsafe { std::slice::from_raw_parts(t.u_max, t.control_dim) }.to_vec();
        if u_max.iter().any(|u| !(u.is_finite() && *u >= 0.0)) {
            return Err(plugin_error(&what, format!("declares bounds u_max {u_max:?}: need finite values ≥ 0")));
        }
        Ok(Arc::new(Self {
            functions: Functions { create, destroy, reset, step },
            name,
            state_dim: t.state_dim,
            control_dim: t.control_dim,
            dt: t.dt,
            u_max,
            _library: library,
        }))
    }

    /// The plugin's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The bounds every command is clamped into.
    pub fn u_max(&self) -> &[f64] {
        &self.u_max
    }

    /// The state dimension the table declares.
    pub fn state_dim(&self) -> usize {
        self.state_dim
    }

    /// A new instance of the plugin's system, configured by `config` (JSON).
    pub fn system(self: &Arc<Self>, config: &serde_json::Value) -> Result<DynamicSystem> {
        let text = CString::new(config.to_string()).map_err(|e| plugin_error(&self.name, e.to_string()))?;
        let mut err = vec![0 as c_char; 1024];
        let instance = (self.functions.create)(text.as_ptr(), err.as_mut_ptr(), err.len());
        if instance.is_null() {
            let last = err.len() - 1;
            err[last] = 0;
            // SAFETY: the buffer is NUL-terminated (its last byte was just set).
            let msg = unsafe { CStr::from_ptr(err.as_ptr()) }.to_string_lossy().into_owned();
            return Err(plugin_error(format!("system plugin {}: config", self.name), msg));
        }
        Ok(DynamicSystem { plugin: Arc::clone(self), instance })
    }
}

/// One instance of a plugin's system.
pub struct DynamicSystem {
    plugin: Arc<SystemPlugin>,
    instance: *mut c_void,
}

// SAFETY: the instance is owned by this value and used through `&mut self` only.
unsafe impl Send for DynamicSystem {}

impl Drop for DynamicSystem {
    fn drop(&mut self) {
        (self.plugin.functions.destroy)(self.instance);
    }
}

impl DynamicSystem {
    fn check(&self, code: i32, what: &str, x: &[f64]) -> Result<()> {
        if code != 0 {
            return Err(plugin_error(
                format!("system plugin {}", self.plugin.name),
                format!("{what} failed (code {code})"),
            ));
        }
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(Error::NotFinite {
                what: format!("system plugin {}: {what}, state entry {i}", self.plugin.name),
            });
        }
        Ok(())
    }
}

impl System for DynamicSystem {
    fn state_dim(&self) -> usize {
        self.plugin.state_dim
    }
    fn control_dim(&self) -> usize {
        self.plugin.control_dim
    }
    fn dt(&self) -> f64 {
        self.plugin.dt
    }

    fn run_trial(&mut self, controller: &mut dyn Controller, steps: usize, rng: &mut StdRng) -> Result<Trajectory> {
        let p = &self.plugin;
        let mut x = vec![0.0; p.state_dim];
        let code = (p.functions.reset)(self.instance, rng.next_u64(), x.as_mut_ptr());
        self.check(code, "reset", &x)?;
        let mut states = vec![x.clone()];
        let mut controls = Vec::with_capacity(steps);
        for k in 0..steps {
            let u = controller.control(k, &DVector::from_column_slice(&x));
            if u.len() != p.control_dim {
                return Err(Error::Dimension {
                    what: format!("system plugin {}: the controller's command at step {}", p.name, k + 1),
                    expected: p.control_dim,
                    got: u.len(),
                });
            }
            let safe: Vec<f64> = u
                .iter()
                .zip(&p.u_max)
                .map(|(&v, &bound)| if v.is_nan() { 0.0 } else { v.clamp(-bound, bound) })
                .collect();
            let code = (p.functions.step)(self.instance, safe.as_ptr(), x.as_mut_ptr());
            self.check(code, &format!("step {}", k + 1), &x)?;
            controls.push(safe);
            states.push(x.clone());
        }
        Ok(Trajectory { states, controls, dt: p.dt })
    }
}
