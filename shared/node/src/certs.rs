//! A local certificate authority and one certificate per service, for zenoh's TLS with mutual
//! authentication (`aip certs`, the compose cell's `certs` service, the TLS tests).
//!
//! Layout of a certificate directory (every file PEM; keys readable by their owner only):
//!
//! ```text
//! ca.pem             the CA's certificate: every node trusts it (root_ca_certificate)
//! ca-key.pem         the CA's private key: needed only to add certificates; keep it off the robot
//! NAME.pem           NAME's certificate, signed by the CA, common name NAME (the subject the
//!                    router's access_control knows it by), subject alt names NAME + --host ...
//! NAME-key.pem       NAME's private key
//! ```
//!
//! Existing files are kept: running it again with a new name adds that certificate with the
//! same CA (how a host joins), and the CA is made only when `ca.pem` is not there. `--force`
//! replaces the named certificates (not the CA).

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use rcgen::{BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose};

/// The services of a cell, each with its own certificate by default: the router, the four
/// services and `operator` (a person's `aip watch` / `zenoh subscribe`: read-only).
pub const CELL_NAMES: [&str; 6] = ["router", "sequencer", "primitives", "arm-sim", "recorder", "operator"];

/// What [`make`] was asked for.
#[derive(Debug, Clone)]
pub struct Request {
    /// The directory (created if missing).
    pub dir: PathBuf,
    /// One certificate per name (its common name and first DNS name).
    pub names: Vec<String>,
    /// More subject alt names for every certificate made now (DNS names or IP addresses),
    /// e.g. the router's host name as other hosts reach it.
    pub hosts: Vec<String>,
    /// Validity in days.
    pub days: u32,
    /// Replace the named certificates that exist.
    pub force: bool,
    /// Sign with the CA in this directory instead of `dir`'s (which gets a copy of `ca.pem`,
    /// never the CA's key): a directory for another host, holding only what it needs.
    pub ca_dir: Option<PathBuf>,
}

/// What [`make`] did: files written and kept.
#[derive(Debug, Default, PartialEq)]
pub struct Made {
    /// Whether the CA was made now (false: an existing `ca.pem` signed the new certificates).
    pub new_ca: bool,
    /// The names whose certificate was written.
    pub written: Vec<String>,
    /// The names whose certificate existed and was kept.
    pub kept: Vec<String>,
}

/// A name a certificate can carry: what a zenoh access_control subject and a DNS name allow.
fn check_name(name: &str) -> Result<()> {
    if name.is_empty() || name.len() > 63 {
        bail!("certificate name {name:?}: 1 to 63 characters");
    }
    if !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '.') || name.starts_with(['-', '.']) {
        bail!("certificate name {name:?}: letters, digits, '-' and '.' only, not first");
    }
    Ok(())
}

/// The certificate of `name` in `dir`.
pub fn cert_path(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{name}.pem"))
}

/// The private key of `name` in `dir`.
pub fn key_path(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{name}-key.pem"))
}

/// The CA certificate in `dir`.
pub fn ca_path(dir: &Path) -> PathBuf {
    dir.join("ca.pem")
}

/// Writes `text` to `path` atomically (temporary file, fsync, rename), readable by its owner
/// only when `private`.
fn write_file(path: &Path, text: &str, private: bool) -> Result<()> {
    let tmp = path.with_extension("tmp");
    let mut o = std::fs::OpenOptions::new();
    o.write(true).create(true).truncate(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        o.mode(if private { 0o600 } else { 0o644 });
    }
    let mut f = o.open(&tmp).with_context(|| format!("{}: cannot create", tmp.display()))?;
    f.write_all(text.as_bytes()).and_then(|_| f.sync_all()).with_context(|| format!("{}: cannot write", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("{}: cannot rename to {}", tmp.display(), path.display()))?;
    // a container (root) writing into a folder of the host's user: the files become that
    // user's, so that `aip watch --tls` on the host can read the operator's key
    #[cfg(unix)]
    if let Some(dir) = path.parent()
        && let Ok(m) = std::fs::metadata(dir)
    {
        use std::os::unix::fs::MetadataExt;
        let _ = std::os::unix::fs::chown(path, Some(m.uid()), Some(m.gid()));
    }
    Ok(())
}

fn validity(params: &mut CertificateParams, days: u32) {
    let now = time::OffsetDateTime::now_utc();
    // an hour of slack for clocks that differ between hosts
    params.not_before = now - time::Duration::hours(1);
    params.not_after = now + time::Duration::days(days as i64);
}

/// Makes the CA (when `ca.pem` is missing) and a certificate per name, as [`Request`] says.
pub fn make(req: &Request) -> Result<Made> {
    if req.names.is_empty() {
        bail!("no certificate names given");
    }
    if req.days == 0 {
        bail!("--days 0: a certificate must be valid for at least a day");
    }
    for n in &req.names {
        check_name(n)?;
    }
    for h in &req.hosts {
        if h.parse::<std::net::IpAddr>().is_err() {
            check_name(h).with_context(|| format!("--host {h:?}: neither an IP address nor a DNS name"))?;
        }
    }
    let dir = &req.dir;
    std::fs::create_dir_all(dir).with_context(|| format!("{}: cannot create the directory", dir.display()))?;
    let mut made = Made::default();
    let ca_dir = req.ca_dir.as_deref().unwrap_or(dir);
    let (ca_cert, ca_key) = (ca_path(ca_dir), ca_dir.join("ca-key.pem"));
    if ca_dir != dir && !ca_cert.exists() {
        bail!("--ca {}: no ca.pem there (make the cell's certificates first: aip certs --out {})", ca_dir.display(), ca_dir.display());
    }
    let issuer = if ca_cert.exists() {
        let key = std::fs::read_to_string(&ca_key)
            .with_context(|| format!("{}: the CA's key is needed to sign new certificates (ca.pem exists)", ca_key.display()))?;
        let key = KeyPair::from_pem(&key).with_context(|| format!("{}: not a PEM private key", ca_key.display()))?;
        let pem = std::fs::read_to_string(&ca_cert).with_context(|| format!("{}: cannot read", ca_cert.display()))?;
        if ca_dir != dir {
            write_file(&ca_path(dir), &pem, false)?;
        }
        Issuer::from_ca_cert_pem(&pem, key).with_context(|| format!("{}: not a PEM CA certificate", ca_cert.display()))?
    } else {
        let mut params = CertificateParams::default();
        params.distinguished_name.push(DnType::CommonName, "aip cell CA");
        params.distinguished_name.push(DnType::OrganizationName, "aip");
        params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
        params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
        validity(&mut params, req.days.max(3650));
        let key = KeyPair::generate().context("generating the CA's key")?;
        let cert = params.self_signed(&key).context("signing the CA's certificate")?;
        write_file(&ca_key, &key.serialize_pem(), true)?;
        write_file(&ca_cert, &cert.pem(), false)?;
        made.new_ca = true;
        Issuer::new(params, key)
    };
    for name in &req.names {
        let (cert, key) = (cert_path(dir, name), key_path(dir, name));
        if cert.exists() && key.exists() && !req.force {
            made.kept.push(name.clone());
            continue;
        }
        let mut sans = vec![name.clone()];
        sans.extend(req.hosts.iter().filter(|h| *h != name).cloned());
        // rcgen makes an IP address SAN of what parses as one, a DNS name SAN of the rest
        let mut params = CertificateParams::new(sans).with_context(|| format!("{name}: a subject alt name is not a DNS name"))?;
        params.distinguished_name = rcgen::DistinguishedName::new();
        params.distinguished_name.push(DnType::CommonName, name.as_str());
        params.distinguished_name.push(DnType::OrganizationName, "aip");
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature, KeyUsagePurpose::KeyEncipherment];
        // every node both accepts (a router, a peer) and opens (a client) TLS links
        params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        params.use_authority_key_identifier_extension = true;
        validity(&mut params, req.days);
        let k = KeyPair::generate().with_context(|| format!("generating {name}'s key"))?;
        let c = params.signed_by(&k, &issuer).with_context(|| format!("signing {name}'s certificate"))?;
        write_file(&key, &k.serialize_pem(), true)?;
        write_file(&cert, &c.pem(), false)?;
        made.written.push(name.clone());
    }
    Ok(made)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(dir: &Path, names: &[&str]) -> Request {
        Request {
            dir: dir.into(),
            names: names.iter().map(|s| s.to_string()).collect(),
            hosts: vec![],
            days: 30,
            force: false,
            ca_dir: None,
        }
    }

    #[test]
    fn a_ca_and_certificates_then_a_new_host_signed_by_the_same_ca() {
        let d = tempfile::tempdir().unwrap();
        let m = make(&Request { hosts: vec!["localhost".into(), "127.0.0.1".into()], ..req(d.path(), &["router", "sequencer"]) }).unwrap();
        assert_eq!(m, Made { new_ca: true, written: vec!["router".into(), "sequencer".into()], kept: vec![] });
        let ca = std::fs::read_to_string(ca_path(d.path())).unwrap();
        assert!(ca.starts_with("-----BEGIN CERTIFICATE-----"));
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(key_path(d.path(), "router")).unwrap().permissions().mode();
            assert_eq!(mode & 0o077, 0, "a private key is its owner's only");
        }
        let router = std::fs::read_to_string(cert_path(d.path(), "router")).unwrap();
        // again: kept; a new name: signed by the same CA, which is unchanged
        let m = make(&req(d.path(), &["router", "sequencer-lab2"])).unwrap();
        assert_eq!(m, Made { new_ca: false, written: vec!["sequencer-lab2".into()], kept: vec!["router".into()] });
        assert_eq!(std::fs::read_to_string(ca_path(d.path())).unwrap(), ca);
        assert_eq!(std::fs::read_to_string(cert_path(d.path(), "router")).unwrap(), router);
        let m = make(&Request { force: true, ..req(d.path(), &["router"]) }).unwrap();
        assert_eq!(m.written, vec!["router".to_string()]);
        assert_ne!(std::fs::read_to_string(cert_path(d.path(), "router")).unwrap(), router);
        // a directory for another host: the CA's certificate and its own key, not the CA's key
        let other = d.path().join("lab2");
        let m = make(&Request { ca_dir: Some(d.path().into()), ..req(&other, &["sequencer"]) }).unwrap();
        assert_eq!(m, Made { new_ca: false, written: vec!["sequencer".into()], kept: vec![] });
        assert_eq!(std::fs::read_to_string(ca_path(&other)).unwrap(), ca);
        assert!(!other.join("ca-key.pem").exists());
        assert_ne!(
            std::fs::read_to_string(key_path(&other, "sequencer")).unwrap(),
            std::fs::read_to_string(key_path(d.path(), "sequencer")).unwrap()
        );
        let e = make(&Request { ca_dir: Some(d.path().join("none")), ..req(&other, &["x"]) }).unwrap_err();
        assert!(format!("{e:#}").contains("no ca.pem"), "{e:#}");
    }

    #[test]
    fn bad_names_hosts_and_a_missing_ca_key_are_named() {
        let d = tempfile::tempdir().unwrap();
        let e = make(&req(d.path(), &["arm sim"])).unwrap_err();
        assert!(format!("{e:#}").contains("\"arm sim\""), "{e:#}");
        let e = make(&Request { hosts: vec!["bad host!".into()], ..req(d.path(), &["router"]) }).unwrap_err();
        assert!(format!("{e:#}").contains("--host \"bad host!\""), "{e:#}");
        let e = make(&Request { days: 0, ..req(d.path(), &["router"]) }).unwrap_err();
        assert!(format!("{e:#}").contains("--days 0"), "{e:#}");
        make(&req(d.path(), &["router"])).unwrap();
        std::fs::remove_file(d.path().join("ca-key.pem")).unwrap();
        let e = make(&req(d.path(), &["other"])).unwrap_err();
        assert!(format!("{e:#}").contains("ca-key.pem") && format!("{e:#}").contains("needed"), "{e:#}");
    }
}
