//! Decode + encode of one frame of the bench database (IMU_RATES: five
//! signals, E2E counter and CRC, Intel layout).
#![allow(clippy::expect_used)] // a benchmark whose set-up fails has nothing to measure

use criterion::{Criterion, criterion_group, criterion_main};
use dbc::{Crc8Variant, bench_database};
use std::hint::black_box;

fn bench(c: &mut Criterion) {
    let db = bench_database().expect("bench database");
    let m = db.by_name("IMU_RATES").expect("IMU_RATES").clone();
    let values = [0.0, 0.0, 0.12, -0.34, 0.056];
    let (frame, _) = m.encode(&values, 3, Crc8Variant::SaeJ1850).expect("encode");
    let mut out = [0.0f64; 5];
    c.bench_function("decode_plus_encode_imu_rates", |b| {
        let mut k = 0u8;
        b.iter(|| {
            m.decode(black_box(frame.payload()), &mut out)
                .expect("decode");
            k = (k + 1) % 15;
            black_box(
                m.encode(black_box(&out), k, Crc8Variant::SaeJ1850)
                    .expect("encode"),
            )
        })
    });
    c.bench_function("decode_imu_rates", |b| {
        b.iter(|| {
            m.decode(black_box(frame.payload()), &mut out)
                .map(|_| out[2])
        })
    });
    c.bench_function("lookup_by_id", |b| {
        b.iter(|| db.index_of_id(black_box(0x110), false))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
