//! MuJoCo's warnings into the process's log (`tracing`, target `mujoco`) instead of a
//! `MUJOCO_LOG.TXT` in whatever folder the process runs in.

use std::ffi::{CStr, c_char};
use std::sync::Once;

/// MuJoCo's warning callback: one `tracing` warning per message.
unsafe extern "C" fn warning(msg: *const c_char) {
    if msg.is_null() {
        return;
    }
    // SAFETY: MuJoCo passes a NUL-terminated message that lives for the call.
    let text = unsafe { CStr::from_ptr(msg) }.to_string_lossy();
    tracing::warn!(target: "mujoco", "{}", text.trim_end());
}

/// Routes MuJoCo's warnings into the log, once per process (every model load calls it).
pub fn route_warnings() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // SAFETY: MuJoCo reads this global only when it warns; it is written once, here, before
        // this process loads its first model.
        unsafe {
            mujoco_rs::mujoco_c::mju_user_warning = Some(warning);
        }
    });
}
