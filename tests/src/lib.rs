//! Helpers for the integration tests: start the real service binaries on loopback ports, talk
//! to them from a zenoh client session, stop them with SIGTERM.

pub mod foxglove;

use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use aip_msgs::{Codec, Message};

/// A free TCP port on 127.0.0.1, and one this process has not handed out before.
///
/// Binding port 0 and closing the listener frees the port again, and Linux may give the same
/// port to the next bind: two services of one cell were once both told to listen on it, and the
/// second one exited ("Address already in use", CI of 2026-12-21). So the ports given out are
/// remembered, and a port already given is drawn again. (Another process may still take a port
/// between this call and the service's bind; the tests' services all come from here.)
pub fn free_port() -> u16 {
    static GIVEN: std::sync::Mutex<std::collections::BTreeSet<u16>> = std::sync::Mutex::new(std::collections::BTreeSet::new());
    loop {
        let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        if GIVEN.lock().unwrap_or_else(|e| e.into_inner()).insert(port) {
            return port;
        }
    }
}

/// A running service process; killed when dropped (if still running).
pub struct Service {
    /// The process.
    pub child: Child,
    /// Where its stderr goes.
    pub log: PathBuf,
}

impl Service {
    /// Starts `bin` with `args`, logging to a file under the system temp folder.
    pub fn start(bin: &str, args: &[&str]) -> Service {
        // a name of its own per service started by this process (it used to draw a port for
        // that, one more bind and one port fewer for the services)
        static STARTED: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let log = std::env::temp_dir().join(format!(
            "aip-it-{}-{}-{}.log",
            std::path::Path::new(bin).file_name().unwrap().to_string_lossy(),
            std::process::id(),
            STARTED.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
        ));
        let f = std::fs::File::create(&log).unwrap();
        let child = Command::new(bin)
            .args(args)
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(f)
            .spawn()
            .unwrap_or_else(|e| panic!("start {bin}: {e}"));
        Service { child, log }
    }

    /// Sends SIGTERM and waits (at most `timeout`) for the exit status.
    pub fn terminate(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let _ = Command::new("kill").args(["-TERM", &self.child.id().to_string()]).status();
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }

    /// Kills it at once (SIGKILL).
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Is it still running?
    pub fn running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// What it logged.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Service {
    fn drop(&mut self) {
        if self.running() {
            self.kill();
        }
    }
}

/// The last `n` lines of a log.
pub fn tail_lines(s: &str, n: usize) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// A client session connected to `endpoint` only (no scouting).
pub async fn client(endpoint: &str) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("connect/endpoints", &serde_json::to_string(&[endpoint]).unwrap()).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    zenoh::open(c).await.unwrap()
}

pub use aip_node::wait_alive;

/// Waits until no liveliness token matches `key` (true) or `timeout` passes (false).
pub async fn wait_gone(s: &zenoh::Session, key: &str, timeout: Duration) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        let mut alive = false;
        if let Ok(replies) = s.liveliness().get(key).timeout(Duration::from_millis(500)).await {
            while let Ok(r) = replies.recv_async().await {
                alive |= r.result().is_ok();
            }
        }
        if !alive {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    false
}

/// Publishes `msg` on `key` with its encoding, with blocking congestion control, as the
/// services publish commands: zenoh's default for a put (`Drop`) discards a message whose
/// fragments do not fit the transmit queue in time, and a multi-megabyte command (arm_sim.rs
/// sends 6.5 MB) was lost that way in a CI run on a slow machine, the test then waiting in vain
/// for its status.
pub async fn put<M: Message>(s: &zenoh::Session, key: &str, msg: &M, codec: Codec) {
    let (bytes, enc) = aip_msgs::encode(msg, codec);
    s.put(key, bytes)
        .encoding(zenoh::bytes::Encoding::from(enc.as_str()))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .unwrap();
}

/// A session listening on `endpoint` (peer, no scouting): the one every service of a test cell
/// connects to, as `aip cell`'s own session is.
pub async fn hub(endpoint: &str) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"peer\"").unwrap();
    c.insert_json5("listen/endpoints", &serde_json::to_string(&[endpoint]).unwrap()).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    zenoh::open(c).await.unwrap()
}

/// The options that put a service binary in a test cell: peer, connected to the hub, listening
/// on its own loopback port, no multicast scouting. The port is 0: the kernel gives one at the
/// service's bind, so no other process can take it first (the peers learn it from the hub).
pub fn cell_args(hub: &str, cell: &str) -> Vec<String> {
    ["-m", "peer", "-e", hub, "-l", "tcp/127.0.0.1:0", "--no-multicast-scouting", "--cell", cell].iter().map(|s| s.to_string()).collect()
}

/// Everything a test cell published, decoded, as it arrives.
#[derive(Default, Clone)]
pub struct Seen {
    /// `task/handover`.
    pub handovers: Vec<aip_msgs::Handover>,
    /// `sim/event`.
    pub events: Vec<aip_msgs::SimEvent>,
    /// `robot/command` (first revision of each id only).
    pub commands: Vec<aip_msgs::RobotCommand>,
    /// `task/action`.
    pub actions: Vec<aip_msgs::TaskAction>,
    /// `sequence/prediction`.
    pub predictions: Vec<aip_msgs::Prediction>,
}

impl Seen {
    /// The simulation says the human has every part.
    pub fn finished(&self) -> bool {
        self.events.iter().any(|e| e.event == aip_msgs::SimEventKind::Finished)
    }
    /// Delivered events: (step, label, wanted).
    pub fn delivered(&self) -> Vec<(u32, String, String)> {
        self.events
            .iter()
            .filter_map(|e| match &e.event {
                aip_msgs::SimEventKind::Delivered { step, label, wanted, .. } => Some((*step, label.clone(), wanted.clone())),
                _ => None,
            })
            .collect()
    }
}

/// Collects what cell `cell` publishes into a shared [`Seen`] until the session closes.
pub async fn watch_cell(s: &zenoh::Session, cell: &str) -> std::sync::Arc<std::sync::Mutex<Seen>> {
    let seen = std::sync::Arc::new(std::sync::Mutex::new(Seen::default()));
    let out = seen.clone();
    // a callback, run by zenoh's receiving thread: a bounded channel drained by a task of the
    // test's runtime once held both of the process's receiving threads (full, the task not
    // draining it) and the clean-clone CI's garbage test hung for 25 minutes
    let on_sample = move |smp: zenoh::sample::Sample| {
        let key = smp.key_expr().as_str().to_string();
        let mut g = out.lock().unwrap();
        if key.ends_with("/task/handover") {
            if let Ok(h) = aip_node::decode_sample(&smp) {
                g.handovers.push(h);
            }
        } else if key.ends_with("/sim/event") {
            if let Ok(e) = aip_node::decode_sample(&smp) {
                g.events.push(e);
            }
        } else if key.ends_with("/robot/command") {
            if let Ok(c) = aip_node::decode_sample::<aip_msgs::RobotCommand>(&smp)
                && c.revision == 0
            {
                g.commands.push(c);
            }
        } else if key.ends_with("/task/action") {
            if let Ok(a) = aip_node::decode_sample(&smp) {
                g.actions.push(a);
            }
        } else if key.ends_with("/sequence/prediction")
            && let Ok(p) = aip_node::decode_sample(&smp)
        {
            g.predictions.push(p);
        }
    };
    s.declare_subscriber(format!("aip/{cell}/**")).callback(on_sample).background().await.unwrap();
    seen
}

/// Waits until `done(seen)` or `timeout`; true when done.
pub async fn wait_for(seen: &std::sync::Arc<std::sync::Mutex<Seen>>, timeout: Duration, done: impl Fn(&Seen) -> bool) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < timeout {
        if done(&seen.lock().unwrap()) {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    false
}

#[cfg(test)]
mod tests {
    #[test]
    fn free_port_never_hands_out_a_port_twice() {
        // the kernel's own port-0 draws repeat within a few hundred (birthday odds over ~28k
        // ephemeral ports): 2000 draws from 4 threads must still all differ
        let draws: Vec<u16> = std::thread::scope(|s| {
            let hs: Vec<_> = (0..4).map(|_| s.spawn(|| (0..500).map(|_| super::free_port()).collect::<Vec<_>>())).collect();
            hs.into_iter().flat_map(|h| h.join().unwrap()).collect()
        });
        let distinct: std::collections::BTreeSet<u16> = draws.iter().copied().collect();
        assert_eq!(distinct.len(), draws.len());
    }
}
