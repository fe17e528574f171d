use mtpilco_exo_elbow::{ScenarioConfig, reproduce};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut c = ScenarioConfig::bundled(&args[0]).unwrap();
    if let Some(s) = args.get(1) {
        c.sessions = s.parse().unwrap();
    }
    let out = std::path::PathBuf::from(format!("/tmp/exo-{}", args[0]));
    let r = reproduce(&c, &out, &mut |l| eprintln!("{l}")).unwrap();
    println!("{}", mtpilco_exo_elbow::report::table(&r));
}
