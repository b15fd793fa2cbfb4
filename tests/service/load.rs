//! The load generator against an in-process server (small, no timing claims).

use sved::cli::load::{Encoding, LoadArgs, run};

fn args(url: String) -> LoadArgs {
    LoadArgs {
        url,
        sessions: 3,
        rate: 100.0,
        batch: 5,
        duration: 1.0,
        subscribers: 0,
        window: 2,
        samples: 500,
        no_identification: false,
        api_key: None,
        json: false,
        keep: false,
        timeline: false,
        threads: 1,
        tick: 1.0,
        fields: None,
        encoding: Encoding::Json,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn paced_run_with_subscribers_is_clean() {
    let s = crate::support::start(crate::support::config()).await;
    let a = LoadArgs {
        subscribers: 3,
        ..args(s.base.clone())
    };
    let r = run(&a).await.expect("load run");
    assert!(r.clean(), "{r:?}");
    assert_eq!(r.samples_sent, 300);
    assert_eq!(r.samples_answered, 300);
    assert_eq!(r.frames_sent, 60);
    let subs = r.subscribers.as_ref().expect("subscribers");
    assert_eq!((subs.count, subs.complete, subs.expected), (3, 3, 100));
    if std::path::Path::new("/proc/self/stat").exists() {
        // Where the CPU went: the generator's own share and the server's, as
        // its /metrics reports it (one process here, so the server's covers both).
        let cpu = r.cpu.expect("cpu use");
        assert!(cpu.generator_us_per_frame >= 0.0 && cpu.generator_cores >= 0.0);
        let server = cpu.server_us_per_frame.expect("server CPU from /metrics");
        assert!(server >= cpu.generator_us_per_frame, "{cpu:?}");
        assert!(cpu.machine_busy.is_some_and(|b| (0.0..=1.0).contains(&b)));
        // Said beside the figures: whether the generator's own waits are in them.
        assert!(cpu.generator_scheduling.is_some(), "{cpu:?}");
    }
    // And the machine's speed at the time: the in-process cost of a sample
    // (HTS with identification: between 0.1 and 100 µs on any machine).
    let m = r.reference.as_ref().expect("reference");
    assert!((0.1..100.0).contains(&m.before_us), "{m:?}");
    assert!((0.1..100.0).contains(&m.after_us), "{m:?}");
    // The sessions were deleted at the end.
    let (_, list) = s.get_json("/v1/sessions").await;
    assert_eq!(list.as_array().map(Vec::len), Some(0));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unpaced_run_reports_the_replay_rate() {
    let s = crate::support::start(crate::support::config()).await;
    let a = LoadArgs {
        sessions: 1,
        rate: 0.0,
        batch: 50,
        duration: 30.0,
        ..args(s.base.clone())
    };
    let r = run(&a).await.expect("load run");
    assert!(r.clean(), "{r:?}");
    assert_eq!(r.samples_answered, 500);
    assert!(r.replay_rate.is_some_and(|x| x > 0.0));
    s.stop().await;
}

/// An unpaced run stopped by its duration sends fewer samples than planned:
/// its subscribers then expect the ones the session got, and the run ends
/// once they have them instead of waiting out the 10 s grace for the rest.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unpaced_subscribers_expect_what_was_sent() {
    // A buffer no run of 0.3 s can outrun: a subscriber that falls behind an
    // unpaced producer is rightly told `lagged` (the producer is never slowed),
    // and this test is about what the subscribers expect, not about lag.
    let config = crate::support::Config {
        subscriber_buffer: 1 << 19,
        ..crate::support::config()
    };
    let s = crate::support::start(config).await;
    let a = LoadArgs {
        sessions: 1,
        rate: 0.0,
        batch: 50,
        duration: 0.3,
        samples: 300_000,
        subscribers: 2,
        ..args(s.base.clone())
    };
    let began = std::time::Instant::now();
    let r = run(&a).await.expect("load run");
    let took = began.elapsed();
    assert!(r.clean(), "{r:?}");
    assert!(
        r.samples_answered > 0 && r.samples_answered < 300_000,
        "stopped by its duration: {r:?}"
    );
    let subs = r.subscribers.as_ref().expect("subscribers");
    assert_eq!(
        (subs.count, subs.complete, subs.expected),
        (2, 2, r.samples_answered)
    );
    assert!(
        took < std::time::Duration::from_secs(8),
        "the subscribers stopped waiting once they had every estimate (run took {took:?})"
    );
    s.stop().await;
}

/// `--fields` and `--encoding cbor`: the producers ask for five fields, in
/// CBOR binary frames both ways (one Sample a frame and arrays of five);
/// every answer is counted, none an error frame nor of another shape or
/// fields, and the answers are smaller than the full JSON ones.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cbor_with_selected_fields_is_clean() {
    let s = crate::support::start(crate::support::config()).await;
    let full = run(&LoadArgs {
        batch: 1,
        ..args(s.base.clone())
    })
    .await
    .expect("load run");
    assert!(full.clean(), "{full:?}");
    assert_eq!(full.fields, "all");
    let fields = "t,centre,bounds,realizable,verifiable";
    for (batch, frames) in [(1, 300), (5, 60)] {
        let a = LoadArgs {
            batch,
            fields: Some(fields.into()),
            encoding: Encoding::Cbor,
            ..args(s.base.clone())
        };
        let r = run(&a).await.expect("load run");
        assert!(r.clean(), "{r:?}");
        assert_eq!((r.error_frames, r.unexpected_answers), (0, 0), "{r:?}");
        assert_eq!((r.samples_sent, r.samples_answered), (300, 300));
        assert_eq!(r.frames_sent, frames);
        assert_eq!((r.encoding, r.fields.as_str()), (Encoding::Cbor, fields));
        if batch == 1 {
            assert!(
                r.answer_bytes < full.answer_bytes / 2.0,
                "compact CBOR {} bytes an answer, full JSON {}",
                r.answer_bytes,
                full.answer_bytes
            );
        }
    }
    s.stop().await;
}
