use highmpc::solver::{SolverSettings, Start};
use highmpc::task::{GateMpc, GateState, Mode, MpcConfig, State};

fn main() {
    let mut mpc = GateMpc::new(MpcConfig::default()).unwrap();
    let mut solver = mpc.solver(SolverSettings::default()).unwrap();
    let quad = State::from([-1.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let gate = GateState::new(std::f64::consts::FRAC_PI_2, 0.0);
    for mode in [Mode::High, Mode::Standard] {
        let r = mpc
            .solve(&mut solver, &quad, &gate, 1.25, mode, Start::Cold)
            .unwrap();
        println!(
            "{mode:?}: {:?} J={:.8} it={} kkt={:?} t={:?}",
            r.status, r.objective, r.iterations, r.kkt, r.timing
        );
        println!("u0 = {:?}", solver.inputs()[0].as_slice());
    }
}
