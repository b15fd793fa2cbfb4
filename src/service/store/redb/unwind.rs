//! A panic inside the store's library, caught as an error. redb asserts on
//! some damaged files (a truncated one: "assertion failed:
//! storage.raw_file_len()? >= header.layout().len()") instead of returning
//! an error; [`catch`] turns that into a [`Panicked`] with the message and
//! the place, and keeps the default hook's report (and backtrace) off
//! stderr: the caller reports it in its own words.

use std::cell::{Cell, RefCell};
use std::panic::{self, AssertUnwindSafe};
use std::sync::Once;

/// A panic caught by [`catch`].
#[derive(Clone, Debug, thiserror::Error)]
#[error("{message} (a panic at {location})")]
pub struct Panicked {
    /// The panic's message.
    pub message: String,
    /// Where it was raised.
    pub location: String,
}

thread_local! {
    /// Set on a thread while it runs inside [`catch`].
    static QUIET: Cell<bool> = const { Cell::new(false) };
    /// Where the last quiet panic of this thread was raised.
    static LOCATION: RefCell<Option<String>> = const { RefCell::new(None) };
}

static HOOK: Once = Once::new();

/// Installs, once, a panic hook that only notes the place of a panic on a
/// thread inside [`catch`], and reports every other panic as the hook it
/// replaced would have.
fn install() {
    HOOK.call_once(|| {
        let previous = panic::take_hook();
        panic::set_hook(Box::new(move |info| {
            if QUIET.with(Cell::get) {
                let at = info.location().map(|l| l.to_string());
                LOCATION.with(|l| *l.borrow_mut() = at);
            } else {
                previous(info);
            }
        }));
    });
}

/// Runs `f`; a panic inside it is returned as an error. Only for code whose
/// state is dropped when it fails (nothing `f` touched is used afterwards).
pub fn catch<T>(f: impl FnOnce() -> T) -> Result<T, Panicked> {
    install();
    let was = QUIET.with(|q| q.replace(true));
    let result = panic::catch_unwind(AssertUnwindSafe(f));
    QUIET.with(|q| q.set(was));
    result.map_err(|payload| {
        let message = payload
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| payload.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "a panic without a message".into());
        let location = LOCATION
            .with(|l| l.borrow_mut().take())
            .unwrap_or_else(|| "an unknown place".into());
        Panicked { message, location }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_is_an_error_with_its_message_and_place() {
        assert_eq!(catch(|| 7).unwrap(), 7);
        let e = catch(|| -> u8 { panic!("the file is {} bytes short", 12) }).unwrap_err();
        assert_eq!(e.message, "the file is 12 bytes short");
        assert!(e.location.contains("unwind.rs"), "{e}");
        let e = catch(|| std::panic::panic_any(5u8)).unwrap_err();
        assert_eq!(e.message, "a panic without a message");
        // Outside `catch` the thread is not quiet any more.
        assert!(!QUIET.with(Cell::get));
    }
}
