//! This process's own TLS certificates (those its Zenoh config presents to peers): one already
//! expired is refused before the session opens, and the moment one expires is said in the log.
//! A peer with `close_link_on_expiration` (as the example configs set) closes a link when the
//! certificate of its other end expires, and no peer that checks certificates admits it again, so
//! without this a process would only see its links go and its reconnections fail.

use std::path::PathBuf;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use super::BusError;

/// The settings of a Zenoh config that name a certificate this process presents.
const OWN_CERTIFICATES: [&str; 2] = [
    "transport/link/tls/connect_certificate",
    "transport/link/tls/listen_certificate",
];

/// A certificate this process presents and when it stops being valid.
#[derive(Debug, Clone)]
pub(crate) struct OwnCertificate {
    pub path: PathBuf,
    /// The setting that names it, as in the config file (`transport.link.tls...`).
    pub setting: String,
    /// Its `notAfter`, in seconds since the Unix epoch and as text (UTC).
    pub not_after: i64,
    pub not_after_text: String,
}

impl OwnCertificate {
    /// Every certificate `config` presents (none without TLS).
    pub fn of(config: &zenoh::Config) -> Result<Vec<OwnCertificate>, BusError> {
        let mut found = Vec::new();
        for key in OWN_CERTIFICATES {
            let Ok(json) = config.get_json(key) else {
                continue;
            };
            let Ok(Some(path)) = serde_json::from_str::<Option<String>>(&json) else {
                continue;
            };
            let setting = key.replace('/', ".");
            let bad = |what: String| {
                BusError::Config(format!(
                    "the TLS certificate {path} ({setting} of the Zenoh config) {what}"
                ))
            };
            let pem = std::fs::read(&path).map_err(|e| bad(format!("cannot be read: {e}")))?;
            let (_, pem) = x509_parser::pem::parse_x509_pem(&pem)
                .map_err(|e| bad(format!("is not a PEM certificate: {e}")))?;
            let certificate = pem
                .parse_x509()
                .map_err(|e| bad(format!("is not an X.509 certificate: {e}")))?;
            let not_after = certificate.validity().not_after;
            found.push(OwnCertificate {
                path: PathBuf::from(&path),
                setting,
                not_after: not_after.timestamp(),
                not_after_text: not_after.to_string(),
            });
        }
        Ok(found)
    }

    /// How long it is valid from `now` (zero once expired).
    pub fn left_at(&self, now: SystemTime) -> Duration {
        let now = now
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_secs() as i64);
        Duration::from_secs(self.not_after.saturating_sub(now).max(0) as u64)
    }

    /// Refuses a certificate that has expired already: no peer that checks it would admit this
    /// process.
    pub fn check_valid(&self, now: SystemTime) -> Result<(), BusError> {
        if self.left_at(now).is_zero() {
            return Err(BusError::Config(format!(
                "the TLS certificate {} ({} of the Zenoh config) expired at {}: peers refuse it; renew it (scripts/make-test-certs.sh makes test ones) and start again",
                self.path.display(),
                self.setting,
                self.not_after_text
            )));
        }
        Ok(())
    }

    /// Says in the log, when it comes, that the certificate has expired (a task of the current
    /// tokio runtime).
    pub fn watch(self) {
        let left = self.left_at(SystemTime::now());
        tokio::spawn(async move {
            tokio::time::sleep(left).await;
            tracing::error!(
                certificate = %self.path.display(),
                expired = %self.not_after_text,
                "this process's TLS certificate has expired: a peer that checks expiry (close_link_on_expiration, as configs/zenoh-mtls-coordinator.json5 sets) closes its link to this process, and no peer admits it again; renew the certificate and restart this process"
            );
        });
    }
}
