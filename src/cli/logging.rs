//! Logging for the commands: `RUST_LOG` or a per-command default filter, to stderr, with colour
//! only when stderr is a terminal (a log file or a CI capture gets plain text).
//!
//! Three kinds of Zenoh ERROR are dropped, both from the teardown race between two sessions of a
//! run that ended well, both harmless (the message is for a run that is over), and neither can be
//! ordered away from our side:
//! - `Received <Data|Query|ReplyData> for unknown <key_expr|expr_id>`: a peer closing its session
//!   has already undeclared a key-expression mapping that one of its last messages uses;
//! - `sending on a closed channel` (from Zenoh's FIFO handler): a message of the other process
//!   reached a subscriber or queryable of ours in the instant between our task ending (at the end
//!   of the run) and Zenoh finishing its undeclaration. Queries of ours deliver their replies
//!   through channels of our own, so this message can come from nothing else;
//! - `Unknown token` (from Zenoh's routing): a closing peer undeclared a liveliness token whose
//!   declaration this session never registered (the two crossed); there is nothing to undo.

use std::fmt::Write as _;
use std::io::IsTerminal;

use tracing::field::{Field, Visit};
use tracing::{Event, Metadata, Subscriber};
use tracing_subscriber::layer::{Context, Filter, SubscriberExt as _};
use tracing_subscriber::util::SubscriberInitExt as _;
use tracing_subscriber::Layer as _;

/// Installs the global subscriber; `default` is the filter used when `RUST_LOG` is not set.
pub fn init(default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    // The level filter outermost: an event it drops (Zenoh's many debug and trace events on
    // every message) is then never built, nor read by the teardown filter.
    let layer = tracing_subscriber::fmt::layer()
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        .with_filter(TeardownNoise)
        .with_filter(filter);
    tracing_subscriber::registry().with(layer).init();
}

/// Drops the three Zenoh errors of a session teardown described above.
struct TeardownNoise;

impl TeardownNoise {
    fn is_noise(target: &str, message: &str) -> bool {
        let unknown_expr = target.starts_with("zenoh::api::session")
            && message.starts_with("Received ")
            && (message.contains(" for unknown key_expr")
                || message.contains(" for unknown expr_id"));
        let closed_handler = target.starts_with("zenoh::api::handlers")
            && message.contains("sending on a closed channel");
        let unknown_token =
            target.starts_with("zenoh::net::routing::hat") && message == "Unknown token";
        unknown_expr || closed_handler || unknown_token
    }
}

impl<S: Subscriber> Filter<S> for TeardownNoise {
    fn enabled(&self, _: &Metadata<'_>, _: &Context<'_, S>) -> bool {
        true
    }

    fn event_enabled(&self, event: &Event<'_>, _: &Context<'_, S>) -> bool {
        if !event.metadata().target().starts_with("zenoh::") {
            return true;
        }
        // Zenoh's FIFO handler logs its error as a field (`error=...`), not as the message.
        let mut message = Message(String::new());
        event.record(&mut message);
        !Self::is_noise(event.metadata().target(), &message.0)
    }
}

/// The `message` and `error` fields of an event, as text.
struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" || field.name() == "error" {
            let _ = write!(self.0, "{value:?}");
        }
    }
}

#[cfg(test)]
mod tests {
    use std::sync::{Arc, Mutex};

    use super::TeardownNoise;
    use tracing_subscriber::layer::SubscriberExt as _;
    use tracing_subscriber::Layer as _;

    #[test]
    fn the_filter_reads_zenoh_error_fields() {
        let out = Arc::new(Mutex::new(Vec::<u8>::new()));
        let writer = {
            let out = out.clone();
            move || Sink(out.clone())
        };
        let layer = tracing_subscriber::fmt::layer()
            .with_ansi(false)
            .with_writer(writer)
            .with_filter(TeardownNoise);
        tracing::subscriber::with_default(tracing_subscriber::registry().with(layer), || {
            let error = "sending on a closed channel";
            tracing::error!(target: "zenoh::api::handlers::fifo", %error);
            tracing::error!(target: "zenoh::api::session", "Received Query for unknown key_expr: x");
            tracing::error!(target: "zenoh::api::session", "a real error");
        });
        let text = String::from_utf8(out.lock().unwrap().clone()).unwrap();
        assert!(
            !text.contains("closed channel") && !text.contains("unknown key_expr"),
            "{text}"
        );
        assert!(text.contains("a real error"), "{text}");
    }

    struct Sink(Arc<Mutex<Vec<u8>>>);

    impl std::io::Write for Sink {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }

        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn only_the_teardown_race_is_dropped() {
        assert!(TeardownNoise::is_noise(
            "zenoh::api::handlers::fifo",
            "sending on a closed channel"
        ));
        assert!(TeardownNoise::is_noise(
            "zenoh::net::routing::hat::peer::token",
            "Unknown token"
        ));
        let session = "zenoh::api::session";
        for noise in [
            "Received Query for unknown key_expr: Remote resource 2 not found",
            "Received Data for unknown expr_id: 7",
            "Received ReplyData for unknown key_expr: x",
        ] {
            assert!(TeardownNoise::is_noise(session, noise), "{noise}");
        }
        assert!(!TeardownNoise::is_noise(
            session,
            "Received Data for `a`, which isn't a key expression"
        ));
        assert!(!TeardownNoise::is_noise(
            "zenoh::net::routing",
            "Received Query for unknown key_expr: x"
        ));
    }
}
