//! `cairn-test-certs DIR [PREFIX] [CA-NAME]`: writes a test CA with a
//! server certificate (`localhost`, `127.0.0.1`) and a client certificate
//! into DIR, for the Python TLS tests (`cairn_tests::certs`). Test use
//! only: the keys are written unencrypted.

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let dir = args.next().ok_or_else(|| anyhow::anyhow!("usage: cairn-test-certs DIR [PREFIX] [CA-NAME]"))?;
    let prefix = args.next().unwrap_or_default();
    let ca_name = args.next().unwrap_or_else(|| "Cairn test CA".into());
    std::fs::create_dir_all(&dir)?;
    let pki = cairn_tests::certs::write(std::path::Path::new(&dir), &prefix, &ca_name)?;
    println!("{}", pki.ca.display());
    Ok(())
}
