//! A panic inside tract, turned into an error.
//!
//! tract's ONNX reader and its shape inference trust the model file more than a loader of
//! files from outside may: a damaged file can make them index out of bounds (found by
//! `tests/fuzz_bundle.rs`: a Transpose whose `perm` names axis 101 of a 4-axis tensor).
//! [`contain`] runs such a step under `catch_unwind` and returns the panic's message as an
//! error, so a bad bundle is refused with exit 3 like any other. While it runs, the process's
//! panic hook stays quiet for this thread only (other threads' panics still print), so the
//! user sees one clear refusal rather than a panic report.

use std::cell::Cell;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::Once;

thread_local! {
    static CONTAINED: Cell<bool> = const { Cell::new(false) };
}

static HOOK: Once = Once::new();

/// Runs `f`; a panic in it becomes `Err(message)`.
pub fn contain<T>(f: impl FnOnce() -> T) -> Result<T, String> {
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !CONTAINED.with(Cell::get) {
                previous(info);
            }
        }));
    });
    let outer = CONTAINED.with(|c| c.replace(true));
    let result = catch_unwind(AssertUnwindSafe(f));
    CONTAINED.with(|c| c.set(outer));
    result.map_err(|payload| {
        payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "a panic without a message".into())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_becomes_its_message_and_a_value_passes_through() {
        assert_eq!(contain(|| 5), Ok(5));
        let v: Vec<u8> = Vec::new();
        let i = v.len() + 3;
        let e = contain(|| v[i]).unwrap_err();
        assert!(e.contains("index out of bounds"), "{e}");
        assert_eq!(contain(|| -> u8 { panic!("plain") }).unwrap_err(), "plain");
    }
}
