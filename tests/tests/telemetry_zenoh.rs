//! A real zenoh session: the telemetry publisher of a lockstep flight and a
//! subscriber on loopback. The subscriber receives N samples of every
//! topic with increasing sequence numbers and valid JSON with the schema
//! fields.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use controller::AutopilotParams;
use gateway::sim::lockstep::{RunnerOptions, fly_with};
use gateway::sim::scenario::RunSpec;
use gateway::telemetry::publisher::{StatsView, TOPICS, TelemetryConfig, TelemetryPublisher};
use gateway::telemetry::session::zenoh_config;
use zenoh::Wait;

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .unwrap_or(17447)
}

#[test]
fn subscriber_receives_increasing_sequences_of_valid_json() {
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let cfg = TelemetryConfig {
        vehicle: "t1".into(),
        listen: vec![ep.clone()],
        ..Default::default()
    };
    let mut publisher = TelemetryPublisher::open(cfg).expect("publisher session");
    let sub_session =
        zenoh::open(zenoh_config(None, &[], std::slice::from_ref(&ep)).expect("config"))
            .wait()
            .expect("subscriber session");
    let sub = sub_session
        .declare_subscriber("hil/t1/**")
        .with(zenoh::handlers::FifoChannel::new(100_000))
        .wait()
        .expect("subscriber");
    // wait until the subscriber is connected: publish until the first sample arrives
    let spec = RunSpec {
        adaptive: true,
        ..RunSpec::nominal(1)
    };
    let stats = StatsView {
        status: serde_json::json!({"armed": true}),
        ..Default::default()
    };
    let t0 = Instant::now();
    let mut seen: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    let mut bad = Vec::new();
    let mut activity_max = 0.0f64;
    let result = fly_with(
        &spec,
        &AutopilotParams::default(),
        RunnerOptions {
            record_hz: 0.0,
            ..RunnerOptions::default()
        },
        |s: &gateway::record::FlightRecord| {
            publisher.publish(s, &stats);
            // pace a little so the loopback link keeps up (drop is allowed, gaps are counted)
            if s.t < 3.0 {
                std::thread::sleep(Duration::from_micros(200));
            }
        },
    );
    assert!(result.is_ok());
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        match sub.recv_timeout(Duration::from_millis(500)) {
            Ok(Some(sample)) => {
                let key = sample.key_expr().as_str().to_string();
                let topic = key.rsplit('/').next().unwrap_or("").to_string();
                if *sample.encoding() != zenoh::bytes::Encoding::APPLICATION_JSON {
                    bad.push(format!("{key}: encoding {}", sample.encoding()));
                    continue;
                }
                let text = sample
                    .payload()
                    .try_to_string()
                    .map(|c| c.into_owned())
                    .unwrap_or_default();
                match serde_json::from_str::<serde_json::Value>(&text) {
                    Ok(v)
                        if v["schema"] == 1
                            && v["seq"].is_u64()
                            && v["sim_time"].is_f64()
                            && v["wall_time"].is_f64() =>
                    {
                        if topic == "actuators" {
                            let a = &v["activity"]["surfaces"]["left_aileron"]["rate_rms_dps"];
                            activity_max = activity_max.max(a.as_f64().unwrap_or(-1.0));
                        }
                        seen.entry(topic)
                            .or_default()
                            .push(v["seq"].as_u64().unwrap_or(0));
                    }
                    _ => bad.push(text),
                }
            }
            _ => {
                if !seen.is_empty() {
                    break;
                }
            }
        }
    }
    assert!(
        bad.is_empty(),
        "invalid payloads: {:?}",
        &bad[..bad.len().min(3)]
    );
    for t in TOPICS {
        let seqs = seen
            .get(t)
            .unwrap_or_else(|| panic!("no `{t}` samples in {:?} s", t0.elapsed()));
        assert!(seqs.len() >= 100, "{t}: only {} samples", seqs.len());
        assert!(
            seqs.windows(2).all(|w| w[1] > w[0]),
            "{t}: sequence not increasing"
        );
    }
    // the live actuator-activity figures arrive with the actuators topic
    assert!(
        activity_max > 0.0 && activity_max < 500.0,
        "left aileron command rate in telemetry: {activity_max} °/s"
    );
    // 50 Hz state over a ~115 s flight ≈ 5 700 samples (minus any dropped)
    assert!(
        seen["state"].len() > 3000,
        "state samples {}",
        seen["state"].len()
    );
}

/// Without a listen endpoint a session listens nowhere (zenoh's own peer
/// default is every interface), and multicast scouting is off even when a
/// configuration file turns it on.
#[test]
fn sessions_listen_only_where_asked_and_never_scout() {
    let c = match zenoh_config(None, &[], &["tcp/127.0.0.1:7447".to_string()]) {
        Ok(c) => c,
        Err(e) => panic!("{e}"),
    };
    let listen = c.get_json("listen/endpoints").unwrap_or_default();
    assert!(!listen.contains("tcp"), "listen endpoints {listen}");
    let dir = std::env::temp_dir().join(format!("hil-zcfg-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    let f = dir.join("z.json5");
    let _ = std::fs::write(&f, "{ scouting: { multicast: { enabled: true } } }");
    let c = match zenoh_config(Some(&f), &[], &[]) {
        Ok(c) => c,
        Err(e) => panic!("{e}"),
    };
    assert_eq!(
        c.get_json("scouting/multicast/enabled").unwrap_or_default(),
        "false"
    );
}

/// A second publisher on a taken endpoint names it and suggests
/// `--zenoh-listen` instead of zenoh's bare "Address already in use".
#[test]
fn a_taken_listen_endpoint_is_named_with_the_way_out() {
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let cfg = TelemetryConfig {
        vehicle: "t2".into(),
        listen: vec![ep.clone()],
        ..Default::default()
    };
    let _first = TelemetryPublisher::open(cfg.clone()).expect("first publisher");
    let e = match TelemetryPublisher::open(cfg) {
        Ok(_) => panic!("two publishers listened on {ep}"),
        Err(e) => e.to_string(),
    };
    assert!(e.contains(&ep) && e.contains("--zenoh-listen"), "{e}");
}
