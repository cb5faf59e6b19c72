//! SIGINT/SIGTERM: the first asks running jobs to checkpoint and stop, the second aborts.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Stop `stop` on the first SIGINT/SIGTERM; exit(130) on the second.
pub fn spawn_signal_handler(stop: Arc<AtomicBool>) {
    tokio::spawn(async move {
        let mut n = 0;
        #[cfg(unix)]
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
        loop {
            #[cfg(unix)]
            {
                let t = async {
                    match term.as_mut() {
                        Some(t) => {
                            t.recv().await;
                        }
                        None => std::future::pending::<()>().await,
                    }
                };
                tokio::select! { _ = tokio::signal::ctrl_c() => {}, _ = t => {} }
            }
            #[cfg(not(unix))]
            let _ = tokio::signal::ctrl_c().await;
            n += 1;
            if n == 1 {
                eprintln!("stopping: running jobs checkpoint and become interrupted (signal again to abort)");
                stop.store(true, Ordering::SeqCst);
            } else {
                std::process::exit(130);
            }
        }
    });
}
