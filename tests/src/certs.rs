//! Certificates for the TLS tests, made at test time (nothing secret is
//! committed): a CA, a server certificate for `localhost` and
//! `127.0.0.1`, and a client certificate for mutual TLS, each signed by
//! the CA.

use rcgen::{BasicConstraints, CertificateParams, CertifiedIssuer, DnType, ExtendedKeyUsagePurpose, IsCa, KeyPair, KeyUsagePurpose};
use std::path::{Path, PathBuf};

/// The PEM files of one test PKI, in one directory.
#[derive(Debug, Clone)]
pub struct TestPki {
    /// The CA's certificate (what clients and the server trust).
    pub ca: PathBuf,
    /// The server's certificate and key (`localhost`, `127.0.0.1`).
    pub server_cert: PathBuf,
    /// See `server_cert`.
    pub server_key: PathBuf,
    /// A client certificate and key for mutual TLS (`robot-1`).
    pub client_cert: PathBuf,
    /// See `client_cert`.
    pub client_key: PathBuf,
}

fn ca_params(name: &str) -> anyhow::Result<CertificateParams> {
    let mut p = CertificateParams::new(Vec::<String>::new())?;
    p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    p.distinguished_name.push(DnType::CommonName, name);
    p.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
    Ok(p)
}

fn leaf_params(name: &str, sans: &[&str], usage: ExtendedKeyUsagePurpose) -> anyhow::Result<CertificateParams> {
    let mut p = CertificateParams::new(sans.iter().map(|s| s.to_string()).collect::<Vec<_>>())?;
    p.distinguished_name.push(DnType::CommonName, name);
    p.key_usages = vec![KeyUsagePurpose::DigitalSignature, KeyUsagePurpose::KeyEncipherment];
    p.extended_key_usages = vec![usage];
    Ok(p)
}

/// Writes a new CA (named `ca_name`) with a server and a client
/// certificate into `dir`, as `<prefix>ca.pem`, `<prefix>server.pem`,
/// `<prefix>server.key`, `<prefix>client.pem`, `<prefix>client.key`.
pub fn write(dir: &Path, prefix: &str, ca_name: &str) -> anyhow::Result<TestPki> {
    let ca = CertifiedIssuer::self_signed(ca_params(ca_name)?, KeyPair::generate()?)?;
    let server_key = KeyPair::generate()?;
    let server = leaf_params("localhost", &["localhost", "127.0.0.1"], ExtendedKeyUsagePurpose::ServerAuth)?.signed_by(&server_key, &ca)?;
    let client_key = KeyPair::generate()?;
    let client = leaf_params("robot-1", &["robot-1"], ExtendedKeyUsagePurpose::ClientAuth)?.signed_by(&client_key, &ca)?;
    let path = |name: &str| dir.join(format!("{prefix}{name}"));
    let pki = TestPki {
        ca: path("ca.pem"),
        server_cert: path("server.pem"),
        server_key: path("server.key"),
        client_cert: path("client.pem"),
        client_key: path("client.key"),
    };
    std::fs::write(&pki.ca, ca.pem())?;
    std::fs::write(&pki.server_cert, server.pem())?;
    std::fs::write(&pki.server_key, server_key.serialize_pem())?;
    std::fs::write(&pki.client_cert, client.pem())?;
    std::fs::write(&pki.client_key, client_key.serialize_pem())?;
    Ok(pki)
}
