//! `aip certs`: a local CA and one certificate per service, for zenoh's TLS with mutual
//! authentication and the router's access control (docs/deploy.md).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

#[derive(Args)]
pub struct CertsArgs {
    /// The directory to write (created if missing). Existing certificates are kept; the CA is
    /// made only when DIR/ca.pem is missing, and signs whatever is added later.
    #[arg(short, long, value_name = "DIR")]
    out: PathBuf,
    /// A certificate for NAME: its common name, which the router's access_control knows it by
    /// (repeatable or comma-separated; default: router, sequencer, primitives, arm-sim,
    /// recorder, operator).
    #[arg(long = "name", value_name = "NAME", value_delimiter = ',')]
    names: Vec<String>,
    /// Another name or address the certificates are valid for (repeatable or comma-separated):
    /// the router's host name or IP address as other hosts connect to it (quic/HOST:7447).
    #[arg(long = "host", value_name = "HOST", env = "AIP_CERT_HOSTS", value_delimiter = ',')]
    hosts: Vec<String>,
    /// Days the new certificates are valid (the CA: at least ten years).
    #[arg(long, default_value_t = 825)]
    days: u32,
    /// Replace the named certificates that exist (the CA stays).
    #[arg(long)]
    force: bool,
    /// Sign with the CA in this directory (made before with --out) and copy only its ca.pem
    /// into --out, never its key: the directory to give another host, e.g.
    /// `aip certs --ca certs --out certs-lab2 --name sequencer`.
    #[arg(long, value_name = "DIR")]
    ca: Option<PathBuf>,
}

pub fn run(a: CertsArgs) -> Result<()> {
    let names = if a.names.is_empty() { aip_node::certs::CELL_NAMES.iter().map(|s| s.to_string()).collect() } else { a.names.clone() };
    let hosts: Vec<String> = a.hosts.iter().map(|h| h.trim().to_string()).filter(|h| !h.is_empty()).collect();
    let made = aip_node::certs::make(&aip_node::certs::Request {
        dir: a.out.clone(),
        names,
        hosts: hosts.clone(),
        days: a.days,
        force: a.force,
        ca_dir: a.ca.clone(),
    })?;
    let dir = a.out.display();
    if made.new_ca {
        println!("{dir}/ca.pem: a new CA (its key {dir}/ca-key.pem signs new certificates: keep it off the robot)");
    } else {
        println!("{dir}/ca.pem: the existing CA signed the new certificates");
    }
    for n in &made.written {
        let also = if hosts.is_empty() { String::new() } else { format!(", also valid for {}", hosts.join(", ")) };
        println!("{dir}/{n}.pem, {dir}/{n}-key.pem: written (common name {n}{also})");
    }
    for n in &made.kept {
        println!("{dir}/{n}.pem: exists, kept (--force replaces it)");
    }
    Ok(())
}
