//! The live server's own tests: addresses, the app's URL, the layout,
//! what a client is counted.

use super::*;

#[test]
fn addresses_parse_or_say_why() {
    assert_eq!(
        parse_addr("127.0.0.1:0").unwrap(),
        "127.0.0.1:0".parse::<SocketAddr>().unwrap()
    );
    assert!(parse_addr("127.0.0.1").unwrap_err().contains("HOST:PORT"));
    assert!(parse_addr("127.0.0.1:99999").is_err());
}

/// A port already taken is refused, naming the address.
#[test]
fn a_port_in_use_is_refused_naming_it() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let address = taken.local_addr().unwrap();
    let Err(e) = Live::start(LiveOptions::new(address), "test") else {
        panic!("served on a port in use");
    };
    assert!(matches!(e, Error::Listen { .. }), "{e:?}");
    assert!(e.to_string().contains(&address.to_string()), "{e}");
}

/// `wait` returns at once for no clients and is interrupted by the flag.
#[test]
fn waiting_ends_on_the_stop_flag() {
    let live = Live::start(LiveOptions::new("127.0.0.1:0".parse().unwrap()), "test").unwrap();
    let stop = AtomicBool::new(false);
    live.wait(0, &stop).unwrap();
    stop.store(true, Ordering::SeqCst);
    assert!(matches!(live.wait(1, &stop), Err(Error::Interrupted)));
    assert_eq!(live.subscribed(), 0);
}

#[test]
fn the_app_url_carries_the_address_encoded() {
    assert_eq!(
        app_url("127.0.0.1:8765".parse().unwrap()),
        "https://app.foxglove.dev?ds=foxglove-websocket&ds.url=ws%3A%2F%2F127.0.0.1%3A8765"
    );
    assert!(app_url("[::1]:8765".parse().unwrap()).ends_with("ws%3A%2F%2F%5B%3A%3A1%5D%3A8765"));
}

/// Every message path of `docs/foxglove-layout.json` names a field of a
/// topic's schema (or is a number: a reference line), every panel of
/// the tree is configured and every configured panel is in the tree.
#[test]
fn the_foxglove_layout_plots_fields_the_schemas_have() {
    let layout: serde_json::Value =
        serde_json::from_str(include_str!("../../../../docs/foxglove-layout.json"))
            .expect("the layout is JSON");
    let configs = layout["configById"].as_object().expect("configById");
    let mut leaves = Vec::new();
    let mut stack = vec![&layout["layout"]];
    while let Some(node) = stack.pop() {
        match node {
            serde_json::Value::String(id) => leaves.push(id.clone()),
            node => {
                assert!(matches!(node["direction"].as_str(), Some("row" | "column")));
                stack.extend([&node["first"], &node["second"]]);
            }
        }
    }
    leaves.sort();
    let mut ids: Vec<String> = configs.keys().cloned().collect();
    ids.sort();
    assert_eq!(leaves, ids, "the tree's panels are the configured ones");
    let field = |path: &str| -> bool {
        let Some((topic, field)) = path.split_once('.') else {
            return false;
        };
        TOPICS
            .iter()
            .any(|t| t.topic == topic && (t.schema)()["properties"].get(field).is_some())
    };
    let mut checked = 0;
    let mut cutoff = None;
    for (id, c) in configs {
        assert!(id.starts_with("Plot!"), "{id}");
        let x = c["xAxisVal"].as_str().expect("xAxisVal");
        assert!(matches!(x, "timestamp" | "custom"), "{id}: {x}");
        if x == "custom" {
            let path = c["xAxisPath"]["value"].as_str().expect("xAxisPath");
            assert!(field(path), "{id}: x axis {path}");
        }
        for p in c["paths"].as_array().expect("paths") {
            let value = p["value"].as_str().expect("value");
            assert_eq!(p["timestampMethod"], "receiveTime", "{id}: log time");
            assert_eq!(p["enabled"], true);
            if let Ok(v) = value.parse::<f64>() {
                cutoff = Some(v);
            } else {
                assert!(field(value), "{id}: {value} is no field of a topic");
            }
            checked += 1;
        }
    }
    assert!(checked >= 10, "{checked} paths");
    assert!(!field("/sma/samples.no_such_field") && !field("/sma/nothing.t_s"));
    assert_eq!(
        cutoff,
        Some(sma_session::config::Safety::default().max_temperature_c),
        "the cutoff line is the default [safety] max_temperature_c"
    );
}

#[test]
fn undelivered_queued_messages_count_as_dropped() {
    let c = Client::new("127.0.0.1:1".parse().unwrap());
    c.queued.store(10, Ordering::SeqCst);
    c.sent.store(7, Ordering::SeqCst);
    c.dropped.store(5, Ordering::SeqCst);
    let r = c.report(&[]);
    assert_eq!((r.sent, r.dropped, r.thinned), (7, 8, 0));
}

/// What is thinned or lost while a client is subscribed is its own:
/// not what came before it subscribed, nor on channels it left.
#[test]
fn a_client_counts_what_was_thinned_while_it_subscribed() {
    let channels: Vec<ChannelCounts> = (0..2).map(|_| ChannelCounts::default()).collect();
    channels[0].thinned.store(100, Ordering::SeqCst);
    channels[1].lost.store(7, Ordering::SeqCst);
    let c = Client::new("127.0.0.1:1".parse().unwrap());
    *lock(&c.subscriptions) = vec![
        Some(Sub {
            id: 1,
            thinned_at: 100,
            lost_at: 0,
        }),
        Some(Sub {
            id: 2,
            thinned_at: 0,
            lost_at: 7,
        }),
    ];
    channels
        .iter()
        .for_each(|ch| ch.subscribers.store(1, Ordering::SeqCst));
    channels[0].thinned.fetch_add(30, Ordering::SeqCst);
    channels[1].lost.fetch_add(4, Ordering::SeqCst);
    let r = c.report(&channels);
    assert_eq!((r.thinned, r.dropped), (30, 4));
    c.unsubscribe_all(&channels);
    channels[0].thinned.fetch_add(1000, Ordering::SeqCst);
    let r = c.report(&channels);
    assert_eq!(
        (r.thinned, r.dropped),
        (30, 4),
        "after it left, nothing more"
    );
    assert!(
        channels
            .iter()
            .all(|ch| ch.subscribers.load(Ordering::SeqCst) == 0)
    );
}

/// Nobody subscribed: nothing is admitted (so nothing is encoded for the
/// clients) and nothing counted as thinned; subscribed, a topic is
/// admitted up to its burst, then thinned and counted.
#[test]
fn a_topic_nobody_subscribed_to_is_not_admitted_nor_counted() {
    let options = LiveOptions {
        address: "127.0.0.1:0".parse().unwrap(),
        rate: 2,
    };
    let mut live = Live::start(options, "test").unwrap();
    let now = Instant::now();
    let samples = crate::SAMPLES;
    assert_eq!(live.admit(samples, now), None);
    assert_eq!(live.admit("/no/such/topic", now), None);
    let counts = &live.shared.channels[0];
    assert_eq!(counts.thinned.load(Ordering::SeqCst), 0);
    counts.subscribers.store(1, Ordering::SeqCst);
    let admitted: Vec<Option<usize>> = (0..5).map(|_| live.admit(samples, now)).collect();
    assert_eq!(admitted, vec![Some(0), Some(0), None, None, None]);
    assert_eq!(live.shared.channels[0].thinned.load(Ordering::SeqCst), 3);
    assert_eq!(live.admit(crate::GOAL, now), None, "no subscriber there");
    live.shared.channels[0]
        .subscribers
        .store(0, Ordering::SeqCst);
    let report = live.finish();
    assert!(report.clients.is_empty());
}
