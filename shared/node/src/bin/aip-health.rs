//! `aip-health`: a health check for the cell's containers (and for a person at a shell).
//!
//! `aip-health` succeeds when a zenoh client session can be opened to the endpoint (`-e`,
//! default `tcp/127.0.0.1:7447`): the router is up and accepts sessions.
//! `aip-health NAME` succeeds when the liveliness token `aip/{cell}/alive/NAME` is
//! visible through the router: the service is up, connected and ready (its subscribers exist).
//! Exit code 0 healthy, 1 not, 2 bad usage; one line on stdout says which.

use std::process::ExitCode;
use std::time::Duration;

use aip_msgs::Keys;
use aip_node::NodeArgs;
use clap::Parser;

#[derive(Parser, Debug)]
#[command(name = "aip-health", version, about = "health check of an aip cell: the router, or one service's liveliness token")]
struct Args {
    /// The service to check, as in its token aip/{cell}/alive/{SERVICE} (sequencer, primitives,
    /// arm-sim, recorder, ...); without it, the router is checked.
    service: Option<String>,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 2.0)]
    timeout: f64,
    #[command(flatten)]
    node: NodeArgs,
}

fn main() -> ExitCode {
    let mut args = Args::parse();
    aip_node::init_tracing_default("error");
    if !(args.timeout > 0.0 && args.timeout.is_finite()) {
        eprintln!("error: --timeout {}: must be a positive number of seconds", args.timeout);
        return ExitCode::from(2);
    }
    let keys = match Keys::new(&args.node.cell) {
        Ok(k) => k,
        Err(e) => {
            eprintln!("error: --cell: {e}");
            return ExitCode::from(2);
        }
    };
    if args.node.mode.is_none() {
        args.node.mode = Some("client".into());
    }
    if args.node.connect.is_empty() && args.node.config.is_none() && std::env::var_os("ZENOH_CONFIG").is_none() {
        args.node.connect.push("tcp/127.0.0.1:7447".into());
    }
    let mut config = match args.node.zenoh_config() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(2);
        }
    };
    // a health check must answer, not wait for the router forever, and it listens on nothing
    let timeout = Duration::from_secs_f64(args.timeout);
    for (k, v) in [
        ("connect/timeout_ms", format!("{}", timeout.as_millis())),
        ("connect/exit_on_failure", "true".into()),
        ("listen/endpoints", "[]".into()),
        ("scouting/multicast/enabled", "false".into()),
    ] {
        if let Err(e) = config.insert_json5(k, &v) {
            eprintln!("error: zenoh config {k} = {v}: {e}");
            return ExitCode::from(2);
        }
    }
    let rt = match aip_node::runtime(1) {
        Ok(rt) => rt,
        Err(code) => return code,
    };
    rt.block_on(async {
        let opened = tokio::time::timeout(timeout, zenoh::open(config)).await;
        let session = match opened {
            Ok(Ok(s)) => s,
            Ok(Err(e)) => {
                println!("unhealthy: no zenoh session: {e}");
                return ExitCode::FAILURE;
            }
            Err(_) => {
                println!("unhealthy: no zenoh session within {:.1} s", args.timeout);
                return ExitCode::FAILURE;
            }
        };
        let code = match &args.service {
            None => {
                println!("healthy: router accepts sessions");
                ExitCode::SUCCESS
            }
            Some(name) => {
                let key = keys.alive(name);
                if aip_node::wait_alive(&session, &key, timeout).await {
                    println!("healthy: {key}");
                    ExitCode::SUCCESS
                } else {
                    println!("unhealthy: no token {key} within {:.1} s", args.timeout);
                    ExitCode::FAILURE
                }
            }
        };
        let _ = session.close().await;
        code
    })
}
