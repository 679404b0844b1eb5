//! `aip-router`: a zenoh router for the cell, built from the same zenoh crate as the services.
//!
//! It is zenoh's own router mode (`mode: "router"`), nothing aip-specific runs in it: it routes
//! `aip/**` between clients (the containers of `docker compose`, a user's `zenoh subscribe`, a
//! sequencer on another host) and keeps their liveliness tokens. It takes a JSON5 config
//! (`-c`, like zenohd) and the usual `-l` / `-e` flags. Why not zenohd: see deploy/README.md.

use std::process::ExitCode;

use aip_node::NodeArgs;
use clap::Parser;

#[derive(Parser, Debug)]
#[command(name = "aip-router", version, about = "zenoh router (zenoh's router mode) for an aip cell")]
struct Args {
    #[command(flatten)]
    node: NodeArgs,
}

fn main() -> ExitCode {
    let mut args = Args::parse();
    aip_node::init_tracing_default("info,zenoh=warn");
    if let Some(m) = args.node.mode.as_deref()
        && m != "router"
    {
        eprintln!("error: --mode {m}: aip-router only runs in router mode");
        return ExitCode::from(2);
    }
    args.node.mode = Some("router".into());
    let config = match args.node.zenoh_config_as("router") {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(2);
        }
    };
    let listen = config.get_json("listen/endpoints").unwrap_or_else(|_| "?".into());
    let rt = match aip_node::runtime(2) {
        Ok(rt) => rt,
        Err(code) => return code,
    };
    rt.block_on(async {
        let session = match zenoh::open(config).await {
            Ok(s) => s,
            Err(e) => {
                tracing::error!("cannot start the router: {e}");
                eprintln!("error: cannot start the router: {e}");
                return ExitCode::FAILURE;
            }
        };
        tracing::info!(zid = %session.zid(), listen = %listen, "router up");
        aip_node::shutdown_signal().await;
        if let Err(e) = session.close().await {
            tracing::warn!("closing the router session: {e}");
        }
        tracing::info!("router stopped");
        ExitCode::SUCCESS
    })
}
