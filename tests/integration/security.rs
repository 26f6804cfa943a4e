//! Who gets in: with a token configured, actors and clients without it or with a wrong one are
//! refused (UNAUTHENTICATED, logged without the value) while authorised actors train; TLS
//! carries the same protocol for clients that trust the learner's CA.

use crate::common::{rt, spec_msg};
use pushback_common::net::{Connect, Token};
use pushback_common::proto::{self, monitor_client::MonitorClient, trainer_client::TrainerClient};
use pushback_tests::*;
use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};
use tonic::Code;

const TOKEN: &str = "s3cret-token-for-the-test-0123456789";
const WRONG: &str = "wrong-token-for-the-test-9876543210";

fn connect(url: &str, token: Option<&str>) -> Connect {
    Connect { token: token.map(|t| Token::new(t).unwrap()), ..Connect::plain(url) }
}

/// The Monitor status through `c`, or the refusal.
async fn status(c: &Connect) -> Result<proto::StatusSnapshot, tonic::Status> {
    let ch = c.channel().await.expect("connects");
    let mut m = MonitorClient::with_interceptor(ch, c.interceptor());
    m.status(proto::StatusRequest {}).await.map(|r| r.into_inner())
}

/// Polls the status (with the token) until `pred` holds, at most `limit`.
async fn wait_status(
    c: &Connect,
    limit: Duration,
    pred: impl Fn(&proto::StatusSnapshot) -> bool,
) -> proto::StatusSnapshot {
    let deadline = Instant::now() + limit;
    loop {
        let s = status(c).await.expect("status with the token");
        if pred(&s) {
            return s;
        }
        assert!(Instant::now() < deadline, "condition not reached in {limit:?}: {s:?}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

#[test]
fn without_the_token_actors_and_clients_are_refused_and_training_goes_on() {
    let dir = temp_dir("auth");
    let token_file = dir.join("token");
    std::fs::write(&token_file, format!("{TOKEN}\n")).unwrap();
    let wrong_file = dir.join("wrong");
    std::fs::write(&wrong_file, WRONG).unwrap();
    let log = dir.join("learner.stderr");
    let run = dir.join("run");
    let tf = token_file.to_str().unwrap();
    let (_learner, url) = start_learner_with(
        &run,
        &Launch { args: &["--steps", "100000000", "--token-file", tf], stderr: Some(&log), ..Launch::default() },
    );
    let mut good = start_actor_with(&url, 4, &Launch { env: &[("PUSHBACK_TOKEN", TOKEN)], ..Launch::default() });
    let mut none = start_actor(&url, 4);
    let wf = wrong_file.to_str().unwrap();
    let mut wrong = start_actor_with(&url, 4, &Launch { args: &["--token-file", wf], ..Launch::default() });
    // Refused actors end with exit code 2 and say why.
    for (name, a) in [("no token", &mut none), ("wrong token", &mut wrong)] {
        let code = a.wait_exit(Duration::from_secs(30));
        assert_eq!(code, Some(2), "the actor with {name} should exit 2");
        let mut text = String::new();
        std::io::Read::read_to_string(a.child.stderr.as_mut().unwrap(), &mut text).unwrap();
        assert!(text.contains("refused this actor's credentials"), "{name}: {text}");
    }
    let rt = rt();
    rt.block_on(async {
        let authed = connect(&url, Some(TOKEN));
        wait_status(&authed, Duration::from_secs(120), |s| s.policy_version >= 2).await;

        // Raw RPCs without or with a wrong token: register, upload, subscribe, weights, run config.
        for token in [None, Some(WRONG)] {
            let c = connect(&url, token);
            let mut t = TrainerClient::with_interceptor(c.channel().await.unwrap(), c.interceptor());
            let reg = proto::RegisterRequest { spec: Some(spec_msg()), build_version: "test".into(), num_envs: 1 };
            let e = t.register(reg).await.unwrap_err();
            assert_eq!(e.code(), Code::Unauthenticated, "register with {token:?}: {e:?}");
            let e = t.upload_trajectories(tokio_stream::iter(Vec::<proto::TrajectoryBatch>::new())).await.unwrap_err();
            assert_eq!(e.code(), Code::Unauthenticated, "upload with {token:?}: {e:?}");
            let e = t.subscribe_weights(proto::SubscribeWeightsRequest { actor_id: 1 }).await.unwrap_err();
            assert_eq!(e.code(), Code::Unauthenticated, "subscribe with {token:?}: {e:?}");
            let e = t.get_weights(proto::GetWeightsRequest { actor_id: 1 }).await.unwrap_err();
            assert_eq!(e.code(), Code::Unauthenticated, "get weights with {token:?}: {e:?}");
            let e = t.get_run_config(proto::GetRunConfigRequest {}).await.unwrap_err();
            assert_eq!(e.code(), Code::Unauthenticated, "run config with {token:?}: {e:?}");
            let e = status(&c).await.unwrap_err();
            assert_eq!(e.code(), Code::Unauthenticated, "monitor with {token:?}: {e:?}");
        }
        // Health stays open for probes.
        let h = Command::new(bin("pushback")).args(["health", &url]).output().unwrap();
        assert!(h.status.success(), "health: {}", String::from_utf8_lossy(&h.stderr));

        // The authorised actor kept training throughout.
        let before = status(&authed).await.unwrap();
        let after =
            wait_status(&authed, Duration::from_secs(120), |s| s.policy_version >= before.policy_version + 2).await;
        assert_eq!(after.connected_actors, 1, "only the authorised actor is connected");
        assert!(after.unauthenticated_requests >= 12, "refusals counted: {}", after.unauthenticated_requests);
    });
    assert_eq!(good.wait_exit(Duration::from_millis(1)), None, "the authorised actor is still running");
    let text = std::fs::read_to_string(&log).unwrap();
    assert!(text.contains("refused an unauthenticated request"), "refusals are logged:\n{text}");
    assert!(text.contains("wrong token") && text.contains("no token"), "with the reason:\n{text}");
    assert!(!text.contains(TOKEN) && !text.contains(WRONG), "no token value in the log:\n{text}");
}

#[test]
fn a_token_that_is_too_short_is_refused_at_start() {
    let dir = temp_dir("short-token");
    let f = dir.join("token");
    std::fs::write(&f, "abc").unwrap();
    let out = Command::new(bin("pushback"))
        .args(["learner", "--listen", "127.0.0.1:0", "--run"])
        .arg(dir.join("run"))
        .arg("--token-file")
        .arg(&f)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("at least 16"), "{err}");
}

/// A CA and a server certificate for 127.0.0.1 / localhost signed by it, made with openssl.
fn make_certs(dir: &Path) -> bool {
    let ext = dir.join("ext.cnf");
    std::fs::write(
        &ext,
        "subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\nkeyUsage=digitalSignature\nextendedKeyUsage=serverAuth\n",
    )
    .unwrap();
    let steps: [&[&str]; 3] = [
        &[
            "req",
            "-x509",
            "-newkey",
            "ec",
            "-pkeyopt",
            "ec_paramgen_curve:prime256v1",
            "-nodes",
            "-keyout",
            "ca.key",
            "-out",
            "ca.pem",
            "-days",
            "2",
            "-subj",
            "/CN=pushback-test-ca",
        ],
        &[
            "req",
            "-newkey",
            "ec",
            "-pkeyopt",
            "ec_paramgen_curve:prime256v1",
            "-nodes",
            "-keyout",
            "key.pem",
            "-out",
            "req.csr",
            "-subj",
            "/CN=localhost",
        ],
        &[
            "x509",
            "-req",
            "-in",
            "req.csr",
            "-CA",
            "ca.pem",
            "-CAkey",
            "ca.key",
            "-CAcreateserial",
            "-out",
            "cert.pem",
            "-days",
            "2",
            "-extfile",
            "ext.cnf",
        ],
    ];
    for args in steps {
        match Command::new("openssl").args(args).current_dir(dir).output() {
            Ok(o) if o.status.success() => {}
            Ok(o) => panic!("openssl {args:?} failed: {}", String::from_utf8_lossy(&o.stderr)),
            // CI installs openssl and sets PUSHBACK_REQUIRE_TLS=1: there the test never skips.
            Err(e) if std::env::var("PUSHBACK_REQUIRE_TLS").as_deref() == Ok("1") => {
                panic!("PUSHBACK_REQUIRE_TLS=1 but openssl cannot run ({e})")
            }
            Err(e) => {
                eprintln!("skipping the TLS test: openssl cannot run ({e}); PUSHBACK_REQUIRE_TLS=1 makes this fail");
                return false;
            }
        }
    }
    true
}

#[test]
fn tls_carries_training_for_clients_that_trust_the_ca() {
    let dir = temp_dir("tls");
    if !make_certs(&dir) {
        return;
    }
    let p = |f: &str| dir.join(f).to_str().unwrap().to_string();
    let (cert, key, ca) = (p("cert.pem"), p("key.pem"), p("ca.pem"));
    let (_learner, url) = start_learner_with(
        &dir.join("run"),
        &Launch { args: &["--steps", "100000000", "--tls-cert", &cert, "--tls-key", &key], ..Launch::default() },
    );
    assert!(url.starts_with("https://"), "{url}");
    let _actor = start_actor_with(&url, 4, &Launch { args: &["--tls-ca", &ca], ..Launch::default() });
    let rt = rt();
    rt.block_on(async {
        let c = Connect { tls_ca: Some(ca.clone().into()), ..Connect::plain(&url) };
        wait_status(&c, Duration::from_secs(120), |s| s.policy_version >= 2).await;
        // Plain HTTP/2 to the TLS port does not get an answer.
        let plain = Connect::plain(url.replace("https://", "http://"));
        let refused = match plain.channel().await {
            Err(_) => true,
            Ok(ch) => MonitorClient::new(ch).status(proto::StatusRequest {}).await.is_err(),
        };
        assert!(refused, "a plaintext client must not be served");
    });
    let ok = Command::new(bin("pushback")).args(["health", &url, "--tls-ca", &ca]).output().unwrap();
    assert!(ok.status.success(), "health over TLS: {}", String::from_utf8_lossy(&ok.stderr));
    // Without the CA the client refuses to connect, with a sentence.
    let no_ca = Command::new(bin("pushback")).args(["health", &url]).output().unwrap();
    assert_eq!(no_ca.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&no_ca.stderr).contains("--tls-ca"));
}

#[test]
fn beyond_the_actor_and_env_limits_registration_is_resource_exhausted() {
    let dir = temp_dir("limits");
    let cfg = write_config(&dir, "envs_per_actor = 2\n[learner]\nmax_actors = 2\nmax_envs_per_actor = 4\n");
    let (_learner, url) = start_learner(&dir.join("run"), &["--config", cfg.to_str().unwrap()]);
    rt().block_on(async {
        let mut t = TrainerClient::connect(url.clone()).await.expect("connects");
        let reg = |num_envs| proto::RegisterRequest { spec: Some(spec_msg()), build_version: "test".into(), num_envs };
        let e = t.register(reg(5)).await.unwrap_err();
        assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
        assert!(e.message().contains("at most 4"), "{}", e.message());
        t.register(reg(4)).await.expect("first actor");
        t.register(reg(1)).await.expect("second actor");
        let e = t.register(reg(1)).await.unwrap_err();
        assert_eq!(e.code(), Code::ResourceExhausted, "{e:?}");
        assert!(e.message().contains("limit"), "{}", e.message());
    });
}

#[test]
fn open_monitor_lets_read_only_calls_through_but_not_trainer_calls() {
    let dir = temp_dir("open-monitor");
    let f = dir.join("token");
    std::fs::write(&f, TOKEN).unwrap();
    let (_learner, url) = start_learner(&dir.join("run"), &["--token-file", f.to_str().unwrap(), "--open-monitor"]);
    rt().block_on(async {
        let anon = connect(&url, None);
        let s = status(&anon).await.expect("the monitor is open");
        assert_eq!(s.task, "cartpole");
        let mut t = TrainerClient::new(anon.channel().await.unwrap());
        let e = t.get_run_config(proto::GetRunConfigRequest {}).await.unwrap_err();
        assert_eq!(e.code(), Code::Unauthenticated, "{e:?}");
    });
    // A missing certificate file is a sentence and exit code 2, not a panic.
    let out = Command::new(bin("pushback"))
        .args(["learner", "--listen", "127.0.0.1:0", "--run"])
        .arg(dir.join("run2"))
        .args(["--tls-cert", "/nonexistent/cert.pem", "--tls-key", "/nonexistent/key.pem"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("reading --tls-cert"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
