//! Helpers shared by the CLI's tests.

/// A zenoh peer session listening on a free loopback port (no multicast scouting), and that
/// endpoint, for an `aip` command to connect to with `-e`.
pub async fn listening_session() -> (zenoh::Session, String) {
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let mut c = zenoh::Config::default();
    c.insert_json5("listen/endpoints", &format!("[\"{ep}\"]")).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false").unwrap();
    (zenoh::open(c).await.unwrap(), ep)
}
