//! `aip-node`: what every aip service needs. A zenoh session from a config file,
//! `ZENOH_CONFIG` or flags (`-c`, `-m`, `-e`, `-l`, like zenoh's own tools); typed publishers and
//! subscribers over `aip-msgs` (every publication carries its schema in its encoding; every
//! received payload is decoded by its encoding, and bad ones are counted and logged, never
//! fatal); the service's liveliness token `aip/{cell}/alive/{service}`; logging from `RUST_LOG`;
//! and shutdown on SIGINT / SIGTERM.

use std::marker::PhantomData;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use aip_msgs::{Codec, Keys, Message, TypedQuery, TypedTopic};
use anyhow::{Result, anyhow};
use clap::Args;
use zenoh::bytes::Encoding;
use zenoh::handlers::FifoChannelHandler;
use zenoh::liveliness::LivelinessToken;
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;

pub mod certs;

/// The zenoh and cell options every aip binary takes.
#[derive(Args, Debug, Clone, Default)]
pub struct NodeArgs {
    /// A zenoh configuration file (JSON5); `ZENOH_CONFIG` is used when not given.
    #[arg(short = 'c', long = "config", value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Zenoh session mode: peer, client or router.
    #[arg(short = 'm', long = "mode", value_name = "MODE")]
    pub mode: Option<String>,
    /// Endpoints to connect to, e.g. tcp/127.0.0.1:7447 (repeatable).
    #[arg(short = 'e', long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. tcp/127.0.0.1:7448 (repeatable).
    #[arg(short = 'l', long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Turn off multicast scouting (use only the endpoints given).
    #[arg(long)]
    pub no_multicast_scouting: bool,
    /// The cell id: every key is aip/{cell}/...
    #[arg(long, env = "AIP_CELL", default_value = "cell")]
    pub cell: String,
    /// Wire format of what this node publishes: postcard or json.
    #[arg(long, env = "AIP_WIRE", default_value = "postcard")]
    pub wire: Codec,
    /// TLS with mutual authentication: a directory made by `aip certs` (ca.pem, NAME.pem,
    /// NAME-key.pem). Endpoints are then quic/HOST:PORT (QUIC, zenoh#2557); the router knows this node by NAME.
    #[arg(long, env = "AIP_TLS", value_name = "DIR")]
    pub tls: Option<PathBuf>,
    /// The certificate to use from --tls (default: the service's own name; `operator` for the
    /// command line).
    #[arg(long, env = "AIP_TLS_NAME", value_name = "NAME")]
    pub tls_name: Option<String>,
    /// Plain publishers and subscribers on the durable topics too: no caches, no sequence
    /// numbers, no recovery queries. For a cell whose sessions share one process and no router
    /// (`aip cell` sets it): nothing there can restart alone, and durability costs it ~9 s of
    /// an assembly's wall time. A node with it and one without still talk to each other.
    #[arg(long, env = "AIP_NO_DURABLE")]
    pub no_durable: bool,
}

impl NodeArgs {
    /// The zenoh configuration these options describe, for the command line (with `--tls`, the
    /// certificate `--tls-name` or else `operator`).
    pub fn zenoh_config(&self) -> Result<zenoh::Config> {
        self.zenoh_config_as("operator")
    }

    /// The zenoh configuration these options describe, for the node `name` (with `--tls`, the
    /// certificate `--tls-name` or else `name`).
    pub fn zenoh_config_as(&self, name: &str) -> Result<zenoh::Config> {
        let mut c = match &self.config {
            Some(p) => zenoh::Config::from_file(p).map_err(|e| anyhow!("{}: not a usable zenoh config: {e}", p.display()))?,
            None if std::env::var_os("ZENOH_CONFIG").is_some() => zenoh::Config::from_env().map_err(|e| anyhow!("ZENOH_CONFIG: {e}"))?,
            None => zenoh::Config::default(),
        };
        let set = |c: &mut zenoh::Config, key: &str, value: String| {
            c.insert_json5(key, &value).map_err(|e| anyhow!("zenoh config {key} = {value}: {e}"))
        };
        if let Some(m) = &self.mode {
            if !["peer", "client", "router"].contains(&m.as_str()) {
                return Err(anyhow!("--mode {m:?}: use peer, client or router"));
            }
            set(&mut c, "mode", format!("{m:?}"))?;
        }
        if !self.connect.is_empty() {
            set(&mut c, "connect/endpoints", serde_json::to_string(&self.connect)?)?;
        }
        if !self.listen.is_empty() {
            set(&mut c, "listen/endpoints", serde_json::to_string(&self.listen)?)?;
        }
        if self.no_multicast_scouting {
            set(&mut c, "scouting/multicast/enabled", "false".into())?;
        }
        if let Some(dir) = &self.tls {
            let name = self.tls_name.as_deref().unwrap_or(name);
            let (ca, cert, key) = (certs::ca_path(dir), certs::cert_path(dir, name), certs::key_path(dir, name));
            for f in [&ca, &cert, &key] {
                if !f.is_file() {
                    return Err(anyhow!(
                        "--tls {}: no {} (make it with `aip certs --out {} --name {name}`)",
                        dir.display(),
                        f.display(),
                        dir.display()
                    ));
                }
            }
            let path = |p: &std::path::Path| serde_json::to_string(&p.to_string_lossy()).expect("a string serialises");
            // the same certificate on both sides of a link: a client connects with it, a router
            // or a peer listens with it; every link must show one signed by the CA
            for (k, v) in [
                ("transport/link/tls/root_ca_certificate", path(&ca)),
                ("transport/link/tls/listen_certificate", path(&cert)),
                ("transport/link/tls/listen_private_key", path(&key)),
                ("transport/link/tls/connect_certificate", path(&cert)),
                ("transport/link/tls/connect_private_key", path(&key)),
                ("transport/link/tls/enable_mtls", "true".into()),
            ] {
                set(&mut c, k, v)?;
            }
        }
        Ok(c)
    }
}

/// Logs to stderr, filtered by `RUST_LOG` (default `info`).
pub fn init_tracing() {
    init_tracing_default("info")
}

/// Logs to stderr, filtered by `RUST_LOG`, or by `default` when it is not set.
pub fn init_tracing_default(default: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    use std::io::IsTerminal;
    let ansi = std::io::stderr().is_terminal();
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_ansi(ansi).with_writer(std::io::stderr).try_init();
}

/// Resolves when the process gets SIGINT or SIGTERM.
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        let mut term = signal(SignalKind::terminate()).expect("install the SIGTERM handler");
        tokio::select! {
            _ = tokio::signal::ctrl_c() => tracing::info!("SIGINT: shutting down"),
            _ = term.recv() => tracing::info!("SIGTERM: shutting down"),
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

/// The multi-threaded tokio runtime zenoh needs (it refuses the current-thread scheduler),
/// with `workers` threads; the error is printed, ready to become exit code 1.
pub fn runtime(workers: usize) -> Result<tokio::runtime::Runtime, std::process::ExitCode> {
    tokio::runtime::Builder::new_multi_thread().worker_threads(workers).enable_all().build().map_err(|e| {
        eprintln!("error: cannot start the runtime: {e}");
        std::process::ExitCode::FAILURE
    })
}

/// The body of every service binary: logging from `RUST_LOG`, a two-thread runtime, the node
/// opened (its liveliness token declared), `body` run until it returns (normally on SIGINT /
/// SIGTERM, see [`shutdown_signal`]), the session closed cleanly. Errors are logged and printed,
/// and give exit code 1.
pub fn serve(service: &str, args: &NodeArgs, body: impl AsyncFnOnce(&Node) -> Result<()>) -> std::process::ExitCode {
    init_tracing();
    let rt = match runtime(2) {
        Ok(rt) => rt,
        Err(code) => return code,
    };
    let r = rt.block_on(async {
        let node = Node::open(service, args).await?;
        let r = body(&node).await;
        node.close().await?;
        r
    });
    match r {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Waits up to `timeout` for a liveliness token on `key` (asking every 50 ms); true when one
/// answers.
pub async fn wait_alive(session: &zenoh::Session, key: &str, timeout: std::time::Duration) -> bool {
    let t0 = std::time::Instant::now();
    loop {
        let left = timeout.saturating_sub(t0.elapsed());
        let ask = left.min(std::time::Duration::from_millis(300)).max(std::time::Duration::from_millis(10));
        if let Ok(replies) = session.liveliness().get(key).timeout(ask).await {
            while let Ok(r) = replies.recv_async().await {
                if r.result().is_ok() {
                    return true;
                }
            }
        }
        if t0.elapsed() >= timeout {
            return false;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
}

/// Counts of received payloads that could not be used, and the rate limit of their warnings.
#[derive(Debug, Default)]
pub struct RejectCounter {
    count: AtomicU64,
    limit: std::sync::Mutex<WarnLimit>,
}

impl RejectCounter {
    /// How many payloads were rejected so far.
    pub fn get(&self) -> u64 {
        self.count.load(Ordering::Relaxed)
    }

    /// Counts one rejection; returns its number and, when it may be logged, how many
    /// rejections went unlogged since the last line ([`WarnLimit`]).
    fn reject(&self) -> (u64, Option<u64>) {
        let n = self.count.fetch_add(1, Ordering::Relaxed) + 1;
        let t = std::time::Instant::now();
        let log = self.limit.lock().map(|mut l| l.allow(t)).unwrap_or(Some(0));
        (n, log)
    }
}

/// A token bucket for warnings: a burst of [`WarnLimit::BURST`] lines, then at most
/// [`WarnLimit::PER_SECOND`] a second; each line after a pause says how many were not logged.
/// A flood of garbage (20,000 payloads in 0.15 s) gives a dozen lines, not 20,000; every
/// rejection is still counted.
#[derive(Debug)]
pub struct WarnLimit {
    tokens: f64,
    last: Option<std::time::Instant>,
    suppressed: u64,
}

impl Default for WarnLimit {
    fn default() -> Self {
        WarnLimit { tokens: Self::BURST, last: None, suppressed: 0 }
    }
}

impl WarnLimit {
    /// Lines allowed at once.
    pub const BURST: f64 = 10.0;
    /// Lines allowed per second after the burst.
    pub const PER_SECOND: f64 = 1.0;

    /// At `now`: `Some(k)` to log (with `k` rejections not logged since the last line), or
    /// `None` to count it silently.
    pub fn allow(&mut self, now: std::time::Instant) -> Option<u64> {
        if let Some(last) = self.last {
            self.tokens = (self.tokens + now.saturating_duration_since(last).as_secs_f64() * Self::PER_SECOND).min(Self::BURST);
        }
        self.last = Some(now);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            Some(std::mem::take(&mut self.suppressed))
        } else {
            self.suppressed += 1;
            None
        }
    }
}

/// An open aip node: one zenoh session, its cell's keys, its wire format, its liveliness token.
pub struct Node {
    /// The session.
    pub session: zenoh::Session,
    /// The cell's keys.
    pub keys: Keys,
    /// What this node publishes with.
    pub codec: Codec,
    /// Payloads received and rejected (wrong schema, unknown version, garbage).
    pub rejected: Arc<RejectCounter>,
    name: String,
    token: tokio::sync::Mutex<Option<LivelinessToken>>,
    durable: bool,
}

impl Node {
    /// Opens the session. The service announces itself with [`Node::ready`] once its
    /// subscribers and queryables are declared.
    pub async fn open(service: &str, args: &NodeArgs) -> Result<Self> {
        let keys = Keys::new(&args.cell)?;
        let session = zenoh::open(args.zenoh_config_as(service)?).await.map_err(|e| anyhow!("cannot open the zenoh session: {e}"))?;
        tracing::info!(service, cell = keys.cell(), zid = %session.zid(), wire = %args.wire, "node up");
        Ok(Node {
            session,
            keys,
            codec: args.wire,
            rejected: Arc::new(RejectCounter::default()),
            name: service.to_string(),
            token: tokio::sync::Mutex::new(None),
            durable: !args.no_durable,
        })
    }

    /// The same service on the same session, in another cell: its own keys and liveliness
    /// token, the same rejection counter (a service that serves several cells, as one
    /// sequencer can). Dropping it undeclares its token; closing the session is the original's.
    pub fn in_cell(&self, cell: &str) -> Result<Node> {
        Ok(Node {
            session: self.session.clone(),
            keys: Keys::new(cell)?,
            codec: self.codec,
            rejected: self.rejected.clone(),
            name: self.name.clone(),
            token: tokio::sync::Mutex::new(None),
            durable: self.durable,
        })
    }

    /// Does this node publish and subscribe `topic` durably: a durable topic
    /// ([`Topic::is_durable`](aip_msgs::Topic::is_durable)) on a node without `--no-durable`.
    pub fn is_durable(&self, topic: aip_msgs::Topic) -> bool {
        self.durable && topic.is_durable()
    }

    /// Declares the liveliness token `aip/{cell}/alive/{service}`: the service is ready (its
    /// subscribers exist, so whoever sees the token can talk to it). Idempotent.
    pub async fn ready(&self) -> Result<()> {
        let mut t = self.token.lock().await;
        if t.is_none() {
            let key = self.keys.alive(&self.name);
            *t = Some(self.session.liveliness().declare_token(key.clone()).await.map_err(|e| anyhow!("declare the token {key}: {e}"))?);
            tracing::info!(token = %key, "ready");
        }
        Ok(())
    }

    /// Where this node's session listens, as bound (an endpoint on port 0 shows the port the
    /// kernel gave), e.g. `tcp/127.0.0.1:40123`.
    pub async fn locators(&self) -> Vec<String> {
        self.session.info().locators().await.iter().map(|l| l.to_string()).collect()
    }

    /// Waits up to `timeout` for the liveliness token of `service` in this node's cell
    /// (`aip/{cell}/alive/{service}`); true when it is there.
    pub async fn wait_alive(&self, service: &str, timeout: std::time::Duration) -> bool {
        wait_alive(&self.session, &self.keys.alive(service), timeout).await
    }

    /// A typed publisher on a topic of the cell (`aip_msgs::topics`). On a durable topic
    /// ([`Node::is_durable`]) it is an advanced publisher: it keeps
    /// the last [`Topic::cache_size`](aip_msgs::Topic::cache_size) samples for subscribers that missed them and
    /// numbers its samples, so that a subscriber notices a gap and asks for what it missed
    /// (every [`RECOVERY_PERIOD`], see [`subscribe`]).
    pub async fn publisher<M: Message>(&self, topic: TypedTopic<M>) -> Result<TypedPublisher<M>> {
        let key = self.keys.key(topic.topic);
        let (_, enc) = encoding_of::<M>(self.codec);
        // streams may drop under congestion; commands, actions and events never (Topic::is_stream)
        let congestion = if topic.topic.is_stream() { CongestionControl::Drop } else { CongestionControl::Block };
        let builder = self.session.declare_publisher(key.clone()).encoding(enc).congestion_control(congestion);
        let inner = if self.is_durable(topic.topic) {
            use zenoh_ext::{AdvancedPublisherBuilderExt, CacheConfig, MissDetectionConfig, RepliesConfig};
            // the cache answers at a lower priority than live samples, and drops what a
            // congested link cannot take rather than wait: a late subscriber's history (the
            // restarted recorder's) must never hold the publisher's link (zenoh closes a link
            // blocked for 5 s; the executive's was, and the compose cell stalled). A reply lost
            // so is a sample the subscriber reports as missed.
            let replies = RepliesConfig::default().priority(zenoh::qos::Priority::DataLow).congestion_control(CongestionControl::Drop);
            let p = builder
                .cache(CacheConfig::default().max_samples(topic.topic.cache_size()).replies_config(replies))
                .sample_miss_detection(MissDetectionConfig::default())
                .publisher_detection()
                .await
                .map_err(|e| anyhow!("declare publisher {key}: {e}"))?;
            Publisher::Advanced(p)
        } else {
            Publisher::Plain(builder.await.map_err(|e| anyhow!("declare publisher {key}: {e}"))?)
        };
        Ok(TypedPublisher {
            inner,
            key,
            codec: M::CODEC.unwrap_or(self.codec),
            refused: Arc::new(RejectCounter::default()),
            _m: PhantomData,
        })
    }

    /// A typed subscriber on a topic of the cell (`aip_msgs::topics`). On a durable topic it is
    /// an advanced subscriber: from the first sample of each publisher on, it asks that
    /// publisher's cache every [`RECOVERY_PERIOD`] for anything newer it has not received, and
    /// holds later samples back until a gap is filled, delivering in order; a sample no cache
    /// holds any more is logged as missed. It does not ask for history: a service that starts acts
    /// on what comes from then on.
    pub async fn subscriber<M: Message>(&self, topic: TypedTopic<M>) -> Result<TypedSubscriber<M>> {
        let key = self.keys.key(topic.topic);
        let inner = subscribe(&self.session, &key, self.is_durable(topic.topic), false).await?;
        Ok(TypedSubscriber { inner, rejected: self.rejected.clone(), key, _m: PhantomData })
    }

    /// A typed queryable (`aip_msgs::topics::SEQUENCE_PREDICT`): requests that do not decode
    /// are counted and answered with `bad(error)`.
    pub async fn queryable<Q: Message, R: Message>(&self, q: TypedQuery<Q, R>) -> Result<TypedQueryable<Q, R>> {
        let key = self.keys.key(q.topic);
        let inner = self.session.declare_queryable(key.clone()).await.map_err(|e| anyhow!("declare queryable {key}: {e}"))?;
        let (_, reply_enc) = encoding_of::<R>(self.codec);
        Ok(TypedQueryable { inner, key, codec: self.codec, reply_enc, rejected: self.rejected.clone(), _m: PhantomData })
    }

    /// Asks a typed queryable with `request`, waiting up to `timeout`: every reply, decoded
    /// (an error reply or one that does not decode is an `Err` with the reason).
    pub async fn query<Q: Message, R: Message>(
        &self,
        q: TypedQuery<Q, R>,
        request: &Q,
        timeout: std::time::Duration,
    ) -> Result<Vec<Result<R, String>>> {
        query(&self.session, &self.keys, self.codec, q, request, timeout).await
    }

    /// Watches the liveliness token of `service` in this node's cell: `recv` gives `true`
    /// when it appears (also for one that exists already), `false` when it goes.
    pub async fn watch_alive(&self, service: &str) -> Result<AliveWatch> {
        let key = self.keys.alive(service);
        let inner = self
            .session
            .liveliness()
            .declare_subscriber(key.clone())
            .history(true)
            .await
            .map_err(|e| anyhow!("watch the token {key}: {e}"))?;
        Ok(AliveWatch { inner })
    }

    /// The service's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Closes the session (undeclares everything, the liveliness token included).
    pub async fn close(self) -> Result<()> {
        self.session.close().await.map_err(|e| anyhow!("closing the session: {e}"))
    }
}

/// The zenoh encoding of `M` under `codec`.
pub fn encoding_of<M: Message>(codec: Codec) -> (String, Encoding) {
    let s = aip_msgs::WireEncoding::of::<M>(codec).to_string();
    let e = Encoding::from(s.as_str());
    (s, e)
}

/// Decodes a zenoh sample as `M` by its encoding.
pub fn decode_sample<M: Message>(sample: &Sample) -> Result<M, aip_msgs::DecodeError> {
    let enc = sample.encoding().to_string();
    aip_msgs::decode::<M>(&enc, &sample.payload().to_bytes())
}

/// How often an advanced subscriber asks each publisher it knows for the samples after the last
/// one it got: a lost last sample (also one published while the router was away) arrives within
/// this time of the link coming back. One small query per known publisher and period. The
/// services' own re-sends are faster where it matters: the arm re-announces its command's state
/// every 0.5 s, the executive re-sends a command lost for 1.5 s (`docs/deploy.md`).
///
/// Not zenoh-ext's heartbeat: a subscriber that hears a publisher's heartbeat before any of its
/// samples asks for everything that publisher holds, so a service that starts (or restarts) late
/// would be handed up to [`aip_msgs::keys::DURABLE_CACHE`] old samples: an arm-sim, old
/// commands. Periodic queries start from the first sample it receives.
pub const RECOVERY_PERIOD: std::time::Duration = std::time::Duration::from_millis(2000);

/// How long a recovery query waits for a publisher's cache (zenoh-ext's default is 10 s).
/// Shorter than [`RECOVERY_PERIOD`], so that a service's queries never overlap: zenoh-ext holds
/// every sample after a gap until no recovery query of that publisher is pending, so with
/// queries that outlive the period (10 s queries every 0.5 s, as before) a cache that answered
/// slowly or not at all held a service's input back for good. Now a gap that cannot be filled
/// costs at most this, then the held samples are delivered and the gap is logged as missed.
/// Long enough for a loaded machine: 8 cells on these 2 cores (load 25) had queries take more
/// than 0.4 s by the thousand.
pub const RECOVERY_TIMEOUT: std::time::Duration = std::time::Duration::from_millis(1500);

/// The recovery period of a subscriber that asks for history (the recorder): its first query
/// may fetch a whole cache ([`aip_msgs::keys::DURABLE_CACHE`] samples; ~1.3 MB of commands), so
/// it waits longer ([`HISTORY_TIMEOUT`]), and asks less often so that its queries do not
/// overlap either. A recording is not in the control loop: a gap filled within 5 s is enough.
pub const HISTORY_RECOVERY_PERIOD: std::time::Duration = std::time::Duration::from_millis(5000);

/// How long a history or recovery query of a subscriber with history waits.
pub const HISTORY_TIMEOUT: std::time::Duration = std::time::Duration::from_millis(4000);

/// A zenoh publisher, advanced on durable topics.
enum Publisher {
    Plain(zenoh::pubsub::Publisher<'static>),
    Advanced(zenoh_ext::AdvancedPublisher<'static>),
}

/// A zenoh subscriber, advanced on durable topics.
pub enum Subscriber {
    /// Every other topic.
    Plain(zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>),
    /// A durable topic ([`aip_msgs::Topic::is_durable`]).
    Advanced(zenoh_ext::AdvancedSubscriber<FifoChannelHandler<Sample>>),
}

impl Subscriber {
    /// The next sample; `Err` when the subscriber is closed.
    pub async fn recv_async(&self) -> zenoh::Result<Sample> {
        match self {
            Subscriber::Plain(s) => s.recv_async().await,
            Subscriber::Advanced(s) => s.recv_async().await,
        }
    }

    /// A sample that is there already, without waiting.
    pub fn try_recv(&self) -> zenoh::Result<Option<Sample>> {
        match self {
            Subscriber::Plain(s) => s.try_recv(),
            Subscriber::Advanced(s) => s.try_recv(),
        }
    }
}

/// Subscribes to `key`: plainly, or (`durable`) with an advanced subscriber that recovers missed
/// samples from the publishers' caches and, with `history`, first asks them for what they hold
/// (the recorder, which must have every sample of a durable topic, also those published before
/// it started). A sample that cannot be recovered any more, or not within [`RECOVERY_TIMEOUT`]
/// ([`HISTORY_TIMEOUT`] with `history`), is logged (`missed`) and the samples after it are
/// delivered.
pub async fn subscribe(session: &zenoh::Session, key: &str, durable: bool, history: bool) -> Result<Subscriber> {
    if !durable {
        let s = session.declare_subscriber(key.to_string()).await.map_err(|e| anyhow!("declare subscriber {key}: {e}"))?;
        return Ok(Subscriber::Plain(s));
    }
    let s = advanced(session, key, history).await.map_err(|e| anyhow!("declare subscriber {key}: {e}"))?;
    miss_listener(&s, key).await?;
    Ok(Subscriber::Advanced(s))
}

/// A subscriber that hands every sample to a callback ([`subscribe_callback`]); undeclared on drop.
pub enum CallbackSubscriber {
    /// Every other topic.
    Plain(zenoh::pubsub::Subscriber<()>),
    /// A durable topic.
    Advanced(zenoh_ext::AdvancedSubscriber<()>),
}

/// [`subscribe`], with every sample handed to `callback` on zenoh's own thread instead of a
/// bounded channel. The callback must not block: zenoh's default channel blocks the link's
/// reader when it is full, which pushes back through the router onto the publishers (with
/// `Block` congestion control up to closing their links). The recorder uses it with an
/// unbounded queue, so that a recording that falls behind grows in memory instead of stalling the
/// cell.
pub async fn subscribe_callback(
    session: &zenoh::Session,
    key: &str,
    durable: bool,
    history: bool,
    callback: impl Fn(Sample) + Send + Sync + 'static,
) -> Result<CallbackSubscriber> {
    if !durable {
        let s =
            session.declare_subscriber(key.to_string()).callback(callback).await.map_err(|e| anyhow!("declare subscriber {key}: {e}"))?;
        return Ok(CallbackSubscriber::Plain(s));
    }
    let s = advanced(session, key, history).callback(callback).await.map_err(|e| anyhow!("declare subscriber {key}: {e}"))?;
    miss_listener(&s, key).await?;
    Ok(CallbackSubscriber::Advanced(s))
}

/// An advanced subscriber's builder on `key`: recovery by periodic queries, history if asked.
fn advanced<'a>(
    session: &'a zenoh::Session,
    key: &str,
    history: bool,
) -> zenoh_ext::AdvancedSubscriberBuilder<'a, 'a, 'a, zenoh::handlers::DefaultHandler> {
    use zenoh_ext::{AdvancedSubscriberBuilderExt, HistoryConfig, RecoveryConfig};
    let (period, timeout) = if history { (HISTORY_RECOVERY_PERIOD, HISTORY_TIMEOUT) } else { (RECOVERY_PERIOD, RECOVERY_TIMEOUT) };
    let b = session
        .declare_subscriber(key.to_string())
        .advanced()
        .recovery(RecoveryConfig::default().periodic_queries(period))
        .query_timeout(timeout);
    if history { b.history(HistoryConfig::default().detect_late_publishers()) } else { b }
}

/// Logs the samples of `key` that no cache could give back (`missed`).
async fn miss_listener<H>(s: &zenoh_ext::AdvancedSubscriber<H>, key: &str) -> Result<()> {
    let k = key.to_string();
    s.sample_miss_listener()
        .callback(move |m| tracing::warn!(key = %k, publisher = %m.source().zid(), missed = m.nb(), "samples missed: no publisher's cache holds them any more"))
        .background()
        .await
        .map_err(|e| anyhow!("declare the miss listener of {key}: {e}"))
}

/// Publishes `M` with its encoding.
pub struct TypedPublisher<M> {
    inner: Publisher,
    key: String,
    codec: Codec,
    refused: Arc<RejectCounter>,
    _m: PhantomData<M>,
}

impl<M: Message> TypedPublisher<M> {
    /// Encodes and publishes. A message holding a NaN or an infinity (no receiver would decode
    /// it: [`aip_msgs::finite`]), or encoding to more than
    /// [`aip_msgs::codec::MAX_PAYLOAD_BYTES`], is not published: it is counted
    /// ([`Self::refused`]) and logged, rate-limited, naming the field or the size, and the call
    /// still succeeds, so that one bad value never stops a service. Errors are zenoh's.
    pub async fn put(&self, msg: &M) -> Result<()> {
        self.put_wait(msg)
    }

    /// [`Self::put`], plainly synchronous: zenoh's own `put().await` is (it resolves at once to
    /// the blocking call), so on a topic with blocking congestion control either can hold the
    /// calling thread until the link takes the message, up to zenoh's 5 s before it closes the
    /// link. A loop that must not wait publishes such topics through an [`Outbox`].
    pub fn put_wait(&self, msg: &M) -> Result<()> {
        use zenoh::Wait;
        if let Err(e) = aip_msgs::finite::check(msg) {
            self.refuse(&format!("a non-finite number: {e}"));
            return Ok(());
        }
        let bytes = aip_msgs::codec::encode_bytes(msg, self.codec);
        if bytes.len() > aip_msgs::codec::MAX_PAYLOAD_BYTES {
            self.refuse(&format!("{} bytes, over the payload limit of {}", bytes.len(), aip_msgs::codec::MAX_PAYLOAD_BYTES));
            return Ok(());
        }
        let r = match &self.inner {
            Publisher::Plain(p) => p.put(bytes).wait(),
            Publisher::Advanced(p) => p.put(bytes).wait(),
        };
        r.map_err(|e| anyhow!("publish on {}: {e}", self.key))
    }

    /// Counts a message not published, and logs why (rate-limited).
    fn refuse(&self, why: &str) {
        if let (n, Some(unlogged)) = self.refused.reject() {
            tracing::error!(key = %self.key, schema = M::SCHEMA, reason = why, refused = n, unlogged, "not published");
        }
    }

    /// How many messages were not published (a non-finite number, or over the payload limit).
    pub fn refused(&self) -> u64 {
        self.refused.get()
    }
}

/// Publications handed to a thread of their own, in the order given, so that the loop that
/// makes them never waits on zenoh: a put with blocking congestion control holds its thread
/// while the link is congested (up to 5 s per message before zenoh closes the link), and a
/// task held so cannot even notice SIGTERM. The loop waits only for room in the queue
/// (`capacity` messages), and that wait is an ordinary `await` that a `select!` on the shutdown
/// cancels. Nothing is dropped: a message queued is published, or [`Outbox::close`] says how many
/// zenoh had not taken when it stopped waiting.
pub struct Outbox {
    tx: Option<tokio::sync::mpsc::Sender<Job>>,
    thread: Option<std::thread::JoinHandle<()>>,
    failed: Arc<std::sync::Mutex<Option<String>>>,
    /// Queued and not yet taken by zenoh (the one being published included).
    pending: Arc<AtomicU64>,
    name: String,
}

type Job = Box<dyn FnOnce() -> Result<()> + Send>;

impl Outbox {
    /// Starts the publishing thread (`aip-outbox-{name}`), `capacity` messages of queue.
    pub fn new(name: &str, capacity: usize) -> Result<Self> {
        let (tx, mut rx) = tokio::sync::mpsc::channel::<Job>(capacity.max(1));
        let failed = Arc::new(std::sync::Mutex::new(None));
        let f = failed.clone();
        let pending = Arc::new(AtomicU64::new(0));
        let left = pending.clone();
        let thread = std::thread::Builder::new()
            .name(format!("aip-outbox-{name}"))
            .spawn(move || {
                while let Some(job) = rx.blocking_recv() {
                    let r = job();
                    left.fetch_sub(1, Ordering::Relaxed);
                    if let Err(e) = r {
                        *f.lock().unwrap_or_else(|p| p.into_inner()) = Some(format!("{e:#}"));
                        return;
                    }
                }
            })
            .map_err(|e| anyhow!("start the publishing thread of {name}: {e}"))?;
        Ok(Outbox { tx: Some(tx), thread: Some(thread), failed, pending, name: name.to_string() })
    }

    /// Queues `msg` for `publisher`, waiting for room if the queue is full. Fails once a
    /// publication has failed (zenoh's error, as [`TypedPublisher::put`] gives it).
    pub async fn put<M: Message + Send + Sync + 'static>(&self, publisher: &Arc<TypedPublisher<M>>, msg: M) -> Result<()> {
        let p = publisher.clone();
        let job: Job = Box::new(move || p.put_wait(&msg));
        let Some(tx) = &self.tx else { return Err(self.failure()) };
        // reserve first, so that the count never includes a message a cancelled wait dropped
        let permit = tx.reserve().await.map_err(|_| self.failure())?;
        self.pending.fetch_add(1, Ordering::Relaxed);
        permit.send(job);
        Ok(())
    }

    /// The error of the publication that failed, named after the outbox.
    fn stored_error(&self) -> Option<anyhow::Error> {
        self.failed.lock().unwrap_or_else(|p| p.into_inner()).as_ref().map(|e| anyhow!("{}: {e}", self.name))
    }

    fn failure(&self) -> anyhow::Error {
        self.stored_error().unwrap_or_else(|| anyhow!("{}: the publishing thread stopped", self.name))
    }

    /// Messages queued and not yet handed to zenoh.
    pub fn pending(&self) -> u64 {
        self.pending.load(Ordering::Relaxed)
    }

    /// Publishes what is queued, waiting at most `within` for zenoh to take it. Still waiting
    /// then (a link that takes nothing), it stops waiting and says how many messages zenoh has
    /// not taken (the thread goes on trying while the process lives); a publication that failed
    /// is the error.
    pub async fn close(mut self, within: std::time::Duration) -> Result<()> {
        let t0 = std::time::Instant::now();
        drop(self.tx.take());
        let thread = self.thread.take().expect("the thread is only taken here");
        while !thread.is_finished() {
            if t0.elapsed() >= within {
                anyhow::bail!(
                    "{}: {} messages still waiting for zenoh after {within:?}: not waiting longer (they go out if the link clears while the process lives)",
                    self.name,
                    self.pending()
                );
            }
            tokio::time::sleep(std::time::Duration::from_millis(2)).await;
        }
        let _ = thread.join();
        self.stored_error().map_or(Ok(()), Err)
    }
}

/// Receives `M`: payloads that do not decode are counted, logged and skipped.
pub struct TypedSubscriber<M> {
    inner: Subscriber,
    rejected: Arc<RejectCounter>,
    key: String,
    _m: PhantomData<M>,
}

impl<M: Message> TypedSubscriber<M> {
    /// The next message that decodes; `None` when the subscriber is closed.
    pub async fn recv(&self) -> Option<M> {
        loop {
            let sample = self.inner.recv_async().await.ok()?;
            match decode_sample::<M>(&sample) {
                Ok(m) => return Some(m),
                Err(e) => {
                    if let (n, Some(unlogged)) = self.rejected.reject() {
                        tracing::warn!(key = %self.key, error = %e, rejected = n, unlogged, "ignored a payload");
                    }
                }
            }
        }
    }
}

/// [`Node::query`] on a session of its own (e.g. from a spawned task).
pub async fn query<Q: Message, R: Message>(
    session: &zenoh::Session,
    keys: &Keys,
    codec: Codec,
    q: TypedQuery<Q, R>,
    request: &Q,
    timeout: std::time::Duration,
) -> Result<Vec<Result<R, String>>> {
    let key = keys.key(q.topic);
    aip_msgs::finite::check(request).map_err(|e| anyhow!("query {key}: the request holds a non-finite number: {e}"))?;
    let (_, enc) = encoding_of::<Q>(codec);
    let bytes = aip_msgs::codec::encode_bytes(request, codec);
    let replies = session.get(key.clone()).payload(bytes).encoding(enc).timeout(timeout).await.map_err(|e| anyhow!("query {key}: {e}"))?;
    let mut out = vec![];
    while let Ok(r) = replies.recv_async().await {
        out.push(match r.result() {
            Ok(s) => decode_sample::<R>(s).map_err(|e| format!("reply from {key} does not decode: {e}")),
            Err(e) => Err(format!("error reply from {key}: {:?}", e.payload().try_to_string())),
        });
    }
    Ok(out)
}

/// Requests of a typed queryable.
pub struct TypedQueryable<Q, R> {
    inner: zenoh::query::Queryable<FifoChannelHandler<zenoh::query::Query>>,
    key: String,
    codec: Codec,
    reply_enc: Encoding,
    rejected: Arc<RejectCounter>,
    _m: PhantomData<fn(Q) -> R>,
}

/// One request: its decoded body (or why it does not decode) and the way to answer it.
pub struct Request<'a, Q, R> {
    /// The request, or why it could not be decoded.
    pub body: Result<Q, aip_msgs::DecodeError>,
    query: zenoh::query::Query,
    from: &'a TypedQueryable<Q, R>,
}

impl<Q: Message, R: Message> Request<'_, Q, R> {
    /// Sends the reply (with its encoding); a reply holding a NaN or an infinity is an error
    /// reply naming the field instead ([`aip_msgs::finite`]).
    pub async fn reply(self, reply: &R) -> Result<()> {
        if let Err(e) = aip_msgs::finite::check(reply) {
            let why = format!("the reply held a non-finite number: {e}");
            tracing::error!(key = %self.from.key, schema = R::SCHEMA, error = %e, "an error reply instead of a reply with a non-finite number");
            return self.query.reply_err(why).await.map_err(|e| anyhow!("reply on {}: {e}", self.from.key));
        }
        let bytes = aip_msgs::codec::encode_bytes(reply, self.from.codec);
        self.query
            .reply(self.from.key.clone(), bytes)
            .encoding(self.from.reply_enc.clone())
            .await
            .map_err(|e| anyhow!("reply on {}: {e}", self.from.key))
    }
}

impl<Q: Message, R: Message> TypedQueryable<Q, R> {
    /// The next request; `None` when the queryable is closed. A body that does not decode is
    /// counted as rejected.
    pub async fn recv(&self) -> Option<Request<'_, Q, R>> {
        let query = self.inner.recv_async().await.ok()?;
        let enc = query.encoding().map(|e| e.to_string()).unwrap_or_default();
        let bytes = query.payload().map(|p| p.to_bytes().to_vec()).unwrap_or_default();
        let body = aip_msgs::decode::<Q>(&enc, &bytes);
        if let Err(e) = &body
            && let (n, Some(unlogged)) = self.rejected.reject()
        {
            tracing::warn!(key = %self.key, error = %e, rejected = n, unlogged, "a request that does not decode");
        }
        Some(Request { body, query, from: self })
    }
}

/// A service's liveliness, as it comes and goes.
pub struct AliveWatch {
    inner: zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>,
}

impl AliveWatch {
    /// `Some(true)`: the token appeared; `Some(false)`: it went; `None`: the watch is closed.
    pub async fn recv(&self) -> Option<bool> {
        let s = self.inner.recv_async().await.ok()?;
        Some(s.kind() == zenoh::sample::SampleKind::Put)
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn warnings_are_rate_limited_and_say_how_many_were_not_logged() {
        let t0 = std::time::Instant::now();
        let mut l = WarnLimit::default();
        // a flood of 20,000 in 0.15 s: the burst, then silence
        let logged: Vec<u64> =
            (0..20_000).filter_map(|i| l.allow(t0 + std::time::Duration::from_secs_f64(0.15 * i as f64 / 20_000.0))).collect();
        assert_eq!(logged.len(), 10, "the burst only (plus what 0.15 s refills: nothing whole)");
        assert!(logged.iter().all(|k| *k == 0));
        // a second later one more line, saying how many were not logged
        assert_eq!(l.allow(t0 + std::time::Duration::from_secs_f64(1.2)), Some(19_990));
        assert_eq!(l.allow(t0 + std::time::Duration::from_secs_f64(1.21)), None);
        // after a long quiet the burst is back
        let later = t0 + std::time::Duration::from_secs(60);
        assert_eq!((0..12).filter(|i| l.allow(later + std::time::Duration::from_millis(*i)).is_some()).count(), 10);
    }

    use super::*;
    use aip_msgs::{PredictReply, PredictRequest, Prediction, WristSample, topics};
    use std::time::Duration;

    fn args(listen: Option<&str>, connect: Option<&str>, cell: &str) -> NodeArgs {
        NodeArgs {
            mode: Some("peer".into()),
            listen: listen.map(|l| vec![l.to_string()]).unwrap_or_default(),
            connect: connect.map(|c| vec![c.to_string()]).unwrap_or_default(),
            no_multicast_scouting: true,
            cell: cell.into(),
            ..NodeArgs::default()
        }
    }

    fn free_port() -> String {
        let p = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        format!("tcp/127.0.0.1:{p}")
    }

    #[test]
    fn flags_become_the_zenoh_config_and_bad_ones_are_named() {
        let a = NodeArgs { mode: Some("router".into()), ..args(Some("tcp/127.0.0.1:7999"), Some("tcp/127.0.0.1:7998"), "c") };
        let c = a.zenoh_config().unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"router\"");
        assert_eq!(c.get_json("listen/endpoints").unwrap(), "[\"tcp/127.0.0.1:7999\"]");
        assert_eq!(c.get_json("connect/endpoints").unwrap(), "[\"tcp/127.0.0.1:7998\"]");
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        let e = NodeArgs { mode: Some("server".into()), ..NodeArgs::default() }.zenoh_config().unwrap_err();
        assert!(e.to_string().contains("--mode \"server\""), "{e}");
        let e = NodeArgs { config: Some("/nonexistent/z.json5".into()), ..NodeArgs::default() }.zenoh_config().unwrap_err();
        assert!(e.to_string().contains("/nonexistent/z.json5"), "{e}");
    }

    #[test]
    fn typed_pub_sub_query_and_liveliness_over_loopback() {
        let rt = runtime(2).unwrap();
        rt.block_on(async {
            let ep = free_port();
            let a = Node::open("alpha", &args(Some(&ep), None, "nodetest")).await.unwrap();
            let b = Node::open("beta", &args(None, Some(&ep), "nodetest")).await.unwrap();
            // liveliness: beta is not there until it says it is ready, then goes when it closes
            let watch = a.watch_alive("beta").await.unwrap();
            assert!(!a.wait_alive("beta", Duration::from_millis(300)).await);
            let sub = b.subscriber(topics::HUMAN_WRIST).await.unwrap();
            let qable = b.queryable(topics::SEQUENCE_PREDICT).await.unwrap();
            b.ready().await.unwrap();
            assert_eq!(tokio::time::timeout(Duration::from_secs(5), watch.recv()).await.unwrap(), Some(true));
            assert!(a.wait_alive("beta", Duration::from_secs(5)).await);
            // a typed publication arrives decoded; garbage on the key is counted, not fatal
            let w = WristSample { stamp: 1.5, seq: 7, position: [0.1, 0.2, 0.3] };
            let raw = a.session.declare_publisher(a.keys.human_wrist()).await.unwrap();
            raw.put(vec![1u8, 2, 3]).await.unwrap();
            let p = a.publisher(topics::HUMAN_WRIST).await.unwrap();
            tokio::time::sleep(Duration::from_millis(200)).await;
            p.put(&w).await.unwrap();
            let got = tokio::time::timeout(Duration::from_secs(5), sub.recv()).await.unwrap();
            assert_eq!(got, Some(w.clone()));
            assert_eq!(b.rejected.get(), 1, "the garbage payload is counted");
            // a non-finite number is not published (counted); the call does not fail. The same
            // bits sent raw in postcard are rejected by the receiver's decoder.
            let nan = WristSample { position: [f64::NAN, 0.0, 0.0], ..w.clone() };
            p.put(&nan).await.unwrap();
            assert_eq!(p.refused(), 1);
            let (bytes, _) = aip_msgs::encode(&nan, aip_msgs::Codec::Postcard);
            raw.put(bytes).encoding(zenoh::bytes::Encoding::from("application/octet-stream;aip.WristSample/1")).await.unwrap();
            let next = WristSample { seq: 8, ..w.clone() };
            p.put(&next).await.unwrap();
            let got = tokio::time::timeout(Duration::from_secs(5), sub.recv()).await.unwrap();
            assert_eq!(got, Some(next), "the NaN sample never arrives");
            assert_eq!(b.rejected.get(), 2, "the raw NaN payload is rejected by the decoder");
            // request / reply
            let server = async {
                let r = qable.recv().await.unwrap();
                let h = r.body.as_ref().unwrap().history.clone();
                let p = Prediction {
                    stamp: 0.0,
                    history_len: h.len() as u32,
                    next: Some("SC".into()),
                    sequence: h,
                    row: Some(1),
                    distance: Some(0),
                    confidence: None,
                    ..Prediction::default()
                };
                r.reply(&PredictReply::Ok(p)).await.unwrap();
            };
            let req = PredictRequest { history: vec!["FP".into(), "SP".into()] };
            let (replies, ()) = tokio::join!(a.query(topics::SEQUENCE_PREDICT, &req, Duration::from_secs(5)), server);
            // a reply holding a NaN goes out as an error reply naming the field
            let nan_server = async {
                let r = qable.recv().await.unwrap();
                let p = Prediction { confidence: Some(f64::NAN), ..Prediction::default() };
                r.reply(&PredictReply::Ok(p)).await.unwrap();
            };
            let (nan_replies, ()) = tokio::join!(a.query(topics::SEQUENCE_PREDICT, &req, Duration::from_secs(5)), nan_server);
            let e = nan_replies.unwrap().pop().unwrap().unwrap_err();
            assert!(e.contains("non-finite") && e.contains("confidence"), "{e}");
            let replies = replies.unwrap();
            assert_eq!(replies.len(), 1);
            match &replies[0] {
                Ok(PredictReply::Ok(p)) => assert_eq!((p.history_len, p.next.as_deref()), (2, Some("SC"))),
                other => panic!("unexpected reply {other:?}"),
            }
            b.close().await.unwrap();
            assert_eq!(tokio::time::timeout(Duration::from_secs(5), watch.recv()).await.unwrap(), Some(false));
            a.close().await.unwrap();
        });
    }
    #[test]
    fn an_outbox_keeps_order_loses_nothing_and_never_holds_its_loop_on_a_congested_link() {
        use aip_msgs::{CommandState, RobotStatus};
        use std::sync::atomic::AtomicBool;
        let rt = runtime(2).unwrap();
        rt.block_on(async {
            let ep = free_port();
            let a = Node::open("alpha", &args(Some(&ep), None, "outbox")).await.unwrap();
            let b = Node::open("beta", &args(None, Some(&ep), "outbox")).await.unwrap();
            // beta's callback holds its link's reader until released: alpha's link congests,
            // as it does when a router stops draining it
            let released = Arc::new(AtomicBool::new(false));
            let got = Arc::new(std::sync::Mutex::new(Vec::<u64>::new()));
            let (r, g) = (released.clone(), got.clone());
            let _sub = b
                .session
                .declare_subscriber(b.keys.key(topics::ROBOT_STATUS.topic))
                .callback(move |sample| {
                    while !r.load(Ordering::Relaxed) {
                        std::thread::sleep(Duration::from_millis(5));
                    }
                    g.lock().unwrap().push(decode_sample::<RobotStatus>(&sample).unwrap().id);
                })
                .await
                .unwrap();
            let status = Arc::new(a.publisher(topics::ROBOT_STATUS).await.unwrap());
            tokio::time::sleep(Duration::from_millis(300)).await;
            let outbox = Outbox::new("test", 8).unwrap();
            let msg = |id| RobotStatus { stamp: 0.0, id, revision: 0, state: CommandState::Rejected { reason: "x".repeat(60_000) } };
            // a loop that publishes as fast as it can, racing a deadline: zenoh stops taking
            // messages, the loop waits for room, and the deadline still ends it on time
            let mut queued = 0u64;
            let t0 = std::time::Instant::now();
            let deadline = tokio::time::sleep(Duration::from_millis(1500));
            tokio::pin!(deadline);
            loop {
                tokio::select! {
                    biased;
                    _ = &mut deadline => break,
                    r = outbox.put(&status, msg(queued)) => { r.unwrap(); queued += 1; }
                }
            }
            let late = t0.elapsed();
            assert!(late < Duration::from_millis(1800), "the loop was held {late:?}");
            assert!(outbox.pending() > 0 && queued < 100_000, "{queued} queued, {} pending: the link never congested", outbox.pending());
            // closing while zenoh takes nothing gives up in time and says how many wait
            let t1 = std::time::Instant::now();
            let e = outbox.close(Duration::from_millis(200)).await.unwrap_err().to_string();
            assert!(t1.elapsed() < Duration::from_secs(1), "{:?}", t1.elapsed());
            assert!(e.contains("test:") && e.contains("messages still waiting for zenoh"), "{e}");
            // released within zenoh's 5 s: every message queued arrives, in order
            released.store(true, Ordering::Relaxed);
            let t2 = std::time::Instant::now();
            while got.lock().unwrap().len() < queued as usize && t2.elapsed() < Duration::from_secs(10) {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            assert_eq!(*got.lock().unwrap(), (0..queued).collect::<Vec<_>>(), "{queued} queued");
            // an outbox whose link flows closes cleanly once all is out
            let outbox = Outbox::new("flowing", 8).unwrap();
            for id in queued..queued + 20 {
                outbox.put(&status, msg(id)).await.unwrap();
            }
            outbox.close(Duration::from_secs(5)).await.unwrap();
            let t3 = std::time::Instant::now();
            while got.lock().unwrap().len() < queued as usize + 20 && t3.elapsed() < Duration::from_secs(5) {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            assert_eq!(*got.lock().unwrap(), (0..queued + 20).collect::<Vec<_>>());
            b.close().await.unwrap();
            a.close().await.unwrap();
        });
    }

    /// A client of a router at `ep` that waits for it forever and notices its loss quickly.
    fn client_of(ep: &str, cell: &str) -> NodeArgs {
        NodeArgs { mode: Some("client".into()), ..args(None, Some(ep), cell) }
    }

    async fn open_client(name: &str, ep: &str, cell: &str) -> Node {
        let a = client_of(ep, cell);
        let mut c = a.zenoh_config().unwrap();
        for (k, v) in [
            ("connect/timeout_ms", "-1"),
            ("connect/exit_on_failure", "false"),
            ("connect/retry", "{period_init_ms: 100, period_max_ms: 200, period_increase_factor: 1.5}"),
        ] {
            c.insert_json5(k, v).unwrap();
        }
        let session = zenoh::open(c).await.unwrap();
        Node {
            session,
            keys: Keys::new(cell).unwrap(),
            codec: a.wire,
            rejected: Default::default(),
            name: name.into(),
            token: Default::default(),
            durable: true,
        }
    }

    async fn open_router(ep: &str) -> zenoh::Session {
        let a = NodeArgs { mode: Some("router".into()), ..args(Some(ep), None, "x") };
        zenoh::open(a.zenoh_config().unwrap()).await.unwrap()
    }

    /// A router on a free port (its endpoint) and two clients of cell `cell`, "pub" and "sub".
    async fn router_and_two_clients(cell: &str) -> (String, zenoh::Session, Node, Node) {
        let ep = free_port();
        let router = open_router(&ep).await;
        let (p, s) = (open_client("pub", &ep, cell).await, open_client("sub", &ep, cell).await);
        (ep, router, p, s)
    }

    /// A gap whose publisher's cache never answers (a stalled or hostile cache) holds the
    /// samples after it back for at most one recovery query, not for good: they are delivered
    /// in order and the gap is reported as missed. With zenoh-ext's default 10 s query timeout
    /// and queries every 0.5 s, the queries overlapped and nothing after the gap ever came.
    #[test]
    fn a_gap_no_cache_fills_holds_later_samples_back_for_one_query_only() {
        use zenoh::sample::SourceInfo;
        let rt = runtime(2).unwrap();
        rt.block_on(async {
            let (_, router, p, s) = router_and_two_clients("gap").await;
            let key = s.keys.sequence_prediction();
            let sub = subscribe(&s.session, &key, true, false).await.unwrap();
            // a publisher that numbers its samples as an advanced one does, and a "cache" that
            // takes every recovery query and never answers it
            let publisher = p.session.declare_publisher(key.clone()).await.unwrap();
            let (qtx, qrx) = std::sync::mpsc::channel();
            let _cache = p
                .session
                .declare_queryable(format!("{key}/@adv/**"))
                .callback(move |q| {
                    let _ = qtx.send(q);
                })
                .await
                .unwrap();
            tokio::time::sleep(Duration::from_millis(500)).await;
            let id = publisher.id();
            for sn in [0u32, 1, 3, 4] {
                let bytes = aip_msgs::codec::encode_bytes(&Prediction { history_len: sn, ..Prediction::default() }, Codec::Postcard);
                publisher
                    .put(bytes)
                    .encoding(encoding_of::<Prediction>(Codec::Postcard).1)
                    .source_info(SourceInfo::new(id, sn))
                    .await
                    .unwrap();
            }
            let t0 = std::time::Instant::now();
            let mut got = vec![];
            while got.len() < 4 {
                let Ok(sample) = tokio::time::timeout(Duration::from_secs(8), sub.recv_async()).await else { break };
                got.push(decode_sample::<Prediction>(&sample.unwrap()).unwrap().history_len);
            }
            let waited = t0.elapsed();
            let held: Vec<zenoh::query::Query> = qrx.try_iter().collect();
            assert!(!held.is_empty(), "the subscriber asked the cache for the gap");
            assert_eq!(got, vec![0, 1, 3, 4], "the samples after the gap, in order, once no query is pending");
            // the first query one period after the first sample, then its timeout
            assert!(
                waited < RECOVERY_PERIOD + RECOVERY_TIMEOUT * 2,
                "held back {waited:?} (a query every {RECOVERY_PERIOD:?}, waiting {RECOVERY_TIMEOUT:?})"
            );
            drop((held, sub, publisher));
            p.close().await.unwrap();
            s.close().await.unwrap();
            router.close().await.unwrap();
        });
    }

    #[test]
    fn durable_topics_lose_nothing_across_a_router_restart_and_late_subscribers_get_the_history() {
        let rt = runtime(2).unwrap();
        rt.block_on(async {
            let (ep, router, p, s) = router_and_two_clients("durable").await;
            let publisher = p.publisher(topics::SEQUENCE_PREDICTION).await.unwrap();
            let sub = s.subscriber(topics::SEQUENCE_PREDICTION).await.unwrap();
            tokio::time::sleep(Duration::from_millis(500)).await;
            let msg = |i: u32| Prediction { history_len: i, ..Prediction::default() };
            let next = async || tokio::time::timeout(Duration::from_secs(10), sub.recv()).await.expect("a prediction within 10 s").unwrap();
            for i in 0..3 {
                publisher.put(&msg(i)).await.unwrap();
            }
            for i in 0..3 {
                assert_eq!(next().await.history_len, i);
            }
            // the router goes; what is published meanwhile reaches nobody, then the router
            // comes back on the same port and the clients reconnect
            router.close().await.unwrap();
            tokio::time::sleep(Duration::from_millis(300)).await;
            for i in 3..6 {
                publisher.put(&msg(i)).await.unwrap();
            }
            let router = open_router(&ep).await;
            for i in 3..6 {
                assert_eq!(next().await.history_len, i, "recovered from the publisher's cache, in order");
            }
            // a service that subscribes late gets nothing from before (no replay of old samples,
            // not even after a recovery period), then the live ones
            let fresh = s.subscriber(topics::SEQUENCE_PREDICTION).await.unwrap();
            tokio::time::sleep(RECOVERY_PERIOD * 3).await;
            // live again, and a subscriber that comes late (the recorder) gets the history first
            publisher.put(&msg(6)).await.unwrap();
            assert_eq!(next().await.history_len, 6);
            let first = tokio::time::timeout(Duration::from_secs(10), fresh.recv()).await.unwrap().unwrap();
            assert_eq!(first.history_len, 6, "a late subscriber starts from the live samples");
            let late = subscribe(&s.session, &s.keys.sequence_prediction(), true, true).await.unwrap();
            let mut got = vec![];
            while got.len() < 7 {
                let sample = tokio::time::timeout(Duration::from_secs(10), late.recv_async()).await.expect("history within 10 s").unwrap();
                got.push(decode_sample::<Prediction>(&sample).unwrap().history_len);
            }
            assert_eq!(got, (0..7).collect::<Vec<_>>());
            drop((late, sub, fresh, publisher));
            for n in [p, s] {
                n.close().await.unwrap();
            }
            router.close().await.unwrap();
        });
    }
}
