//! `aip watch`: every sample on a key expression as a JSON line, decoded by its encoding.

use std::time::Duration;

use aip_node::NodeArgs;
use anyhow::{Result, anyhow};
use clap::Args;

#[derive(Args)]
pub struct WatchArgs {
    /// Key expression to watch.
    #[arg(default_value = "aip/**")]
    key: String,
    /// Stop after this many samples.
    #[arg(long)]
    count: Option<u64>,
    /// Stop after this many seconds.
    #[arg(long)]
    timeout: Option<f64>,
    /// Zenoh options (the --cell and --wire options are not used here).
    #[command(flatten)]
    node: NodeArgs,
}

/// One sample as the JSON line `aip watch` prints.
pub fn sample_line(key: &str, encoding: &str, bytes: &[u8]) -> serde_json::Value {
    match aip_msgs::decode_to_json(encoding, bytes) {
        Ok(v) => serde_json::json!({"key": key, "encoding": encoding, "value": v}),
        Err(e) => serde_json::json!({"key": key, "encoding": encoding, "bytes": bytes.len(), "error": e.to_string()}),
    }
}

pub fn run(a: WatchArgs) -> Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    rt.block_on(async {
        let session = zenoh::open(a.node.zenoh_config()?).await.map_err(|e| anyhow!("cannot open the zenoh session: {e}"))?;
        let sub = session.declare_subscriber(a.key.as_str()).await.map_err(|e| anyhow!("--key {:?}: {e}", a.key))?;
        let deadline = a.timeout.map(|t| tokio::time::Instant::now() + Duration::from_secs_f64(t));
        let mut n = 0u64;
        let shutdown = aip_node::shutdown_signal();
        tokio::pin!(shutdown);
        loop {
            let sleep = async {
                match deadline {
                    Some(d) => tokio::time::sleep_until(d).await,
                    None => std::future::pending().await,
                }
            };
            tokio::select! {
                _ = &mut shutdown => break,
                _ = sleep => break,
                s = sub.recv_async() => {
                    let Ok(s) = s else { break };
                    let line = sample_line(s.key_expr().as_str(), &s.encoding().to_string(), &s.payload().to_bytes());
                    println!("{line}");
                    n += 1;
                    if a.count.is_some_and(|c| n >= c) {
                        break;
                    }
                }
            }
        }
        session.close().await.map_err(|e| anyhow!("closing the session: {e}"))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_prediction_shows_its_distribution() {
        let p = aip_msgs::Prediction {
            history_len: 2,
            next: Some("SC".into()),
            predictor: "forecast".into(),
            types: vec![aip_msgs::Probability { name: "screw".into(), p: 0.75 }, aip_msgs::Probability { name: "plate".into(), p: 0.25 }],
            ..Default::default()
        };
        for codec in [aip_msgs::Codec::Postcard, aip_msgs::Codec::Json] {
            let (bytes, enc) = aip_msgs::encode(&p, codec);
            let v = sample_line("aip/cell/sequence/prediction", &enc, &bytes);
            assert_eq!(v["value"]["types"][0]["p"], 0.75, "{v}");
            assert_eq!(v["value"]["predictor"], "forecast");
            assert!(enc.ends_with("aip.Prediction/2"), "{enc}");
        }
    }
}
