//! Proves that `Recorder::push` — the only telemetry call on the real-time path — never touches
//! the heap once the recorder is built: a counting global allocator records every allocation of
//! the pushing thread while armed (the writer thread's allocations are not counted; they are off
//! the real-time path by design).

use modrob::telemetry::{Recorder, Sample, TaskSample};

#[path = "support/counting_alloc.rs"]
mod counting_alloc;
use counting_alloc::allocations;

fn sample(k: u64) -> Sample {
    let mut s = Sample::zero(6);
    s.t = k as f64 * 1e-3;
    s.cycle = k;
    for i in 0..6 {
        s.q_d[i] = (s.t + i as f64).sin();
        s.q[i] = s.q_d[i] - 1e-3;
        s.e[i] = 1e-3;
        s.tau[i] = 2.0 * s.q_d[i];
    }
    if k.is_multiple_of(2) {
        s.task = Some(TaskSample { quat_d: [1.0, 0.0, 0.0, 0.0], quat: [1.0, 0.0, 0.0, 0.0], ..Default::default() });
    }
    s
}

#[test]
fn the_counter_sees_an_allocation() {
    assert_eq!(allocations(|| drop(std::hint::black_box(vec![1u8; 10]))), 1);
}

#[test]
fn push_does_not_allocate_while_the_writer_writes_mcap_and_csv() {
    let dir = std::env::temp_dir().join(format!("modrob-telemetry-noalloc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (m, c) = (dir.join("run.mcap"), dir.join("run.csv"));
    let rec = Recorder::new(Some(&m), Some(&c), true).unwrap();
    let samples: Vec<Sample> = (0..20_000).map(sample).collect();
    let mut accepted = 0u64;
    let n = allocations(|| {
        for s in &samples {
            accepted += u64::from(rec.push(s));
        }
    });
    assert_eq!(n, 0, "push allocated {n} times");
    let r = rec.finish().unwrap();
    assert_eq!(r.written, accepted);
    assert_eq!(r.written + r.dropped, 20_000);
    assert!(r.written > 0);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn push_does_not_allocate_when_the_channel_is_full() {
    // A capacity of 1 and a burst of pushes: most are dropped, and dropping allocates nothing.
    let rec = Recorder::with_capacity(None, None, false, 1).unwrap();
    let s = sample(1);
    let n = allocations(|| {
        for _ in 0..10_000 {
            rec.push(&s);
        }
    });
    assert_eq!(n, 0, "push allocated {n} times");
    let r = rec.finish().unwrap();
    assert_eq!(r.written + r.dropped, 10_000);
    assert!(r.samples.is_empty());
}
