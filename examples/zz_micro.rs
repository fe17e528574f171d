use mtpilco::core::linalg::{matmul, matmul_nt, matmul_tn};
use mtpilco::core::vexp::exp_in_place;
use nalgebra::DMatrix;
use std::time::Instant;
fn t(name: &str, reps: usize, mut f: impl FnMut()) {
    f();
    let t0 = Instant::now();
    for _ in 0..reps {
        f();
    }
    println!("{name:<30} {:.2} us", t0.elapsed().as_secs_f64() * 1e6 / reps as f64);
}
fn main() {
    let n = 100;
    let d = 5;
    let za = DMatrix::from_fn(n, d, |i, k| ((i * 7 + k) % 13) as f64 * 0.01);
    let yb = DMatrix::from_fn(n, d, |i, k| ((i * 3 + k) % 11) as f64 * 0.01);
    let wq = DMatrix::from_fn(n, n, |i, k| ((i * 3 + k) % 11) as f64 * 0.01);
    t("matmul_nt za*yb'", 2000, || {
        std::hint::black_box(matmul_nt(&za, &yb));
    });
    t("nalgebra za*yb'", 2000, || {
        std::hint::black_box(&za * yb.transpose());
    });
    t("matmul wq*yb", 2000, || {
        std::hint::black_box(matmul(&wq, &yb));
    });
    t("nalgebra wq*yb", 2000, || {
        std::hint::black_box(&wq * &yb);
    });
    t("matmul_tn ya'*x", 2000, || {
        std::hint::black_box(matmul_tn(&za, &yb));
    });
    let mut q = wq.clone();
    t("exp 10^4", 2000, || {
        q.copy_from(&wq);
        exp_in_place(q.as_mut_slice());
        std::hint::black_box(&q);
    });
    t("std exp 10^4", 2000, || {
        q.copy_from(&wq);
        q.apply(|x| *x = x.exp());
        std::hint::black_box(&q);
    });
    t("zeros 100x100", 2000, || {
        std::hint::black_box(DMatrix::<f64>::zeros(n, n));
    });
    t("clone 100x100", 2000, || {
        std::hint::black_box(wq.clone());
    });
}
