//! The host driver and the virtual device over a real pseudo-terminal.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use sma_daq::driver::Daq;
use sma_daq::protocol::{Request, Response};
use sma_daq::virtual_device::{serve, virtual_device};
use sma_model::ModelConfig;
use sma_model::SensorNoise;
use tokio_serial::SerialPort;

mod on_pty;
use on_pty::on_pty;

/// Starts a virtual device on a new pty; returns the path and a stop flag.
fn start_device(time_scale: f64) -> (String, Arc<AtomicBool>, std::thread::JoinHandle<()>) {
    on_pty(move |mut master, flag| async move {
        let mut device = virtual_device(
            &ModelConfig::default(),
            time_scale,
            SensorNoise::default(),
            1,
        )
        .expect("device");
        serve(&mut master, &mut device, || flag.load(Ordering::Relaxed))
            .await
            .expect("serves");
    })
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime")
}

#[test]
fn round_trip_over_a_pty() {
    let (path, stop, handle) = start_device(1000.0);
    let rt = runtime();
    rt.block_on(async {
        let mut daq = Daq::connect(&path, 115_200, Duration::from_millis(500))
            .await
            .expect("connects");
        assert_eq!(daq.info().name(), "sma-virtual");
        assert_eq!(daq.info().time_scale, 1000.0);
        let hot = daq.hold(2.8, 15.0).await.expect("hold");
        assert!(hot.strain > 0.032, "fully actuated: {}", hot.strain);
        assert!((hot.temperature_c - 99.7).abs() < 0.5);
        let cold = daq.hold(0.0, 15.0).await.expect("hold");
        assert!(cold.strain < 0.001);
        assert!(
            cold.time_us >= 30_000_000,
            "device time advanced by both holds"
        );
        match daq
            .request(&Request::SetVoltage { voltage_v: 9.0 })
            .await
            .expect("reply")
        {
            Response::Sample(s) => assert_eq!(s.voltage_v, 2.8, "clamped at the limit"),
            other => panic!("{other:?}"),
        }
        daq.request(&Request::SetVoltage { voltage_v: 0.0 })
            .await
            .expect("reply");
    });
    stop.store(true, Ordering::Relaxed);
    handle.join().expect("device thread");
}

#[test]
/// Ten device seconds at 1 kHz: every sample in order, one per millisecond
/// of device time, and every sample the host did not read in time counted
/// by the stream's sequence number (the device drops samples rather than
/// block on a slow host, docs/protocol.md); on a loaded machine a few are.
fn streams_at_a_kilohertz_for_ten_device_seconds_with_every_gap_counted() {
    // Time scale 2: ten device seconds in five real ones, 2,000 frames a second.
    let (path, stop, handle) = start_device(2.0);
    let rt = runtime();
    rt.block_on(async {
        let mut daq = Daq::connect(&path, 115_200, Duration::from_millis(500))
            .await
            .expect("connects");
        daq.request(&Request::SetVoltage { voltage_v: 1.9 })
            .await
            .expect("voltage");
        daq.start_stream(1000.0).await.expect("stream");
        let mut got = Vec::with_capacity(10_000);
        while got.len() < 10_000 {
            let f = daq
                .next_sample()
                .await
                .expect("port ok")
                .expect("samples keep coming");
            got.push(f);
            if got.len() % 500 == 0 {
                daq.request(&Request::Heartbeat).await.expect("heartbeat");
            }
        }
        daq.stop_stream().await.expect("stop");
        daq.request(&Request::SetVoltage { voltage_v: 0.0 })
            .await
            .expect("voltage");
        let mut missed = 0u64;
        for w in got.windows(2) {
            let step = w[1].seq.wrapping_sub(w[0].seq);
            assert!(
                (1..1000).contains(&step),
                "reordered or repeated: {} → {}",
                w[0].seq,
                w[1].seq
            );
            assert_eq!(
                w[1].body.time_us - w[0].body.time_us,
                1000 * u64::from(step),
                "one sample per ms of device time; a gap in the count is a gap in time"
            );
            missed += u64::from(step - 1);
        }
        // A bound against systematic loss, not a speed claim (`sma bench`
        // measures the link's rate).
        assert!(
            missed * 20 < got.len() as u64,
            "{missed} of {} samples missed",
            got.len()
        );
        let span = got.last().expect("samples").body.time_us - got[0].body.time_us;
        assert!(span >= 9_999_000, "{span} µs of device time");
        // The wire heats during the stream, as it should.
        assert!(got.last().expect("samples").body.temperature_c > got[0].body.temperature_c);
    });
    stop.store(true, Ordering::Relaxed);
    handle.join().expect("device thread");
}

/// Item 2 of the safety issue: a host that is alive but does not read (a
/// stopped process) filled the pty while the device streamed, the device
/// blocked in its write, and neither its watchdog nor its temperature check
/// ran: the wire stayed powered. The device must cut the voltage on time
/// and stay responsive to its own stop flag.
#[test]
fn a_host_that_stops_reading_cannot_starve_the_device() {
    use tokio::io::AsyncWriteExt;
    let (tx, rx) = std::sync::mpsc::channel();
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let (path_tx, path_rx) = std::sync::mpsc::channel();
    let device_thread = std::thread::spawn(move || {
        let rt = runtime();
        rt.block_on(async move {
            let (mut master, slave) = tokio_serial::SerialStream::pair().expect("pty");
            path_tx.send(slave.name().expect("pty name")).expect("send");
            drop(slave);
            let mut device =
                virtual_device(&ModelConfig::default(), 20.0, SensorNoise::default(), 1)
                    .expect("device");
            let served = serve(&mut master, &mut device, || flag.load(Ordering::Relaxed)).await;
            let _ = tx.send((served.is_ok(), device.voltage_v(), device.flags()));
        });
    });
    let path = path_rx.recv().expect("path");
    let rt = runtime();
    let slave = rt.block_on(async {
        use tokio_serial::SerialPortBuilderExt;
        let mut slave = tokio_serial::new(&path, 115_200)
            .open_native_async()
            .expect("opens");
        let mut bytes = Vec::new();
        for (seq, body) in [
            (1, Request::Hello),
            (2, Request::SetVoltage { voltage_v: 2.0 }),
            // The fastest stream this device takes: 1 kHz of device time
            // at 20× is 20,000 samples a second, far more than the pty holds.
            (3, Request::StartStream { rate_hz: 1000.0 }),
        ] {
            let mut wire = [0u8; sma_daq::protocol::MAX_WIRE_FRAME];
            let n = sma_daq::protocol::encode(&sma_daq::protocol::Frame { seq, body }, &mut wire)
                .expect("fits");
            bytes.extend_from_slice(&wire[..n]);
        }
        slave.write_all(&bytes).await.expect("write");
        // Then the host neither reads nor writes, past the 1 s watchdog.
        tokio::time::sleep(Duration::from_secs(3)).await;
        slave
    });
    stop.store(true, Ordering::Relaxed);
    let (served, voltage_v, flags) = rx
        .recv_timeout(Duration::from_secs(20))
        .expect("the device loop kept running and saw its stop flag");
    device_thread.join().expect("device thread");
    drop(slave);
    assert!(served);
    assert_eq!(voltage_v, 0.0);
    assert!(
        flags & sma_daq::protocol::status::WATCHDOG != 0,
        "{flags:#x}"
    );
    assert_eq!(flags & sma_daq::protocol::status::STREAMING, 0);
}
