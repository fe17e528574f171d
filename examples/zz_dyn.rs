use mtpilco::core::dynamics::DynamicsModel;
use mtpilco::golden::load_objective_cases;
fn main() {
    let cases = load_objective_cases(std::path::Path::new("tests/golden/value.json")).unwrap();
    let gp = &cases[2].tasks[0].0;
    let m = nalgebra::DVector::from_vec(vec![0.1, 0.2, 0.3, 0.1, 0.05]);
    let s = nalgebra::DMatrix::from_fn(5, 5, |i, j| if i == j { 0.02 } else { 0.001 });
    for _ in 0..3000 {
        std::hint::black_box(DynamicsModel::moments(gp, &m, &s).unwrap());
    }
}
