//! `highmpc solve`: one cold MPC solve of a case.

use super::{experiment_error, read_input, CliError, CliResult};
use highmpc::config::Config;
use highmpc::experiments::solve::solve_case;
use highmpc::experiments::solve::GroupSensitivity;
use highmpc::task::{Case, Mode, SensitivityName};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct SolveArgs {
    /// Case file (JSON), or `-` for standard input. Default: docs/problem.md §7's fixed start, High-MPC,
    /// t_tra = 1.25.
    #[arg(long)]
    case: Option<PathBuf>,
    /// Solve N times from the same cold guess and report the median solve time.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    repeat: u32,
    /// Also differentiate the solution (from its KKT matrix, no re-solve) with respect to a
    /// parameter: t_tra or alpha (High-MPC's weight), x0 (the 10 initial-state components) or
    /// gate (θ, θ̇). Repeatable. JSON: "sensitivity": {NAME: {objective, u0, x, u}}, a vector
    /// parameter giving one column per component.
    #[arg(long = "sensitivity", value_name = "NAME")]
    sensitivities: Vec<SensitivityName>,
    /// Print one JSON object instead of a summary.
    #[arg(long)]
    json: bool,
}

/// A group's derivatives as JSON: a scalar parameter's outputs as the outputs' own shape, a
/// vector parameter's with one column per component.
fn group_json(g: &GroupSensitivity) -> serde_json::Value {
    let vector = g.name.is_vector();
    let cell = |v: &Vec<f64>| match vector {
        true => serde_json::json!(v),
        false => serde_json::json!(v[0]),
    };
    let rows = |r: &[Vec<f64>]| r.iter().map(cell).collect::<Vec<_>>();
    serde_json::json!({
        "objective": cell(&g.objective),
        "u0": rows(&g.inputs[0]),
        "x": g.states.iter().map(|x| rows(x)).collect::<Vec<_>>(),
        "u": g.inputs.iter().map(|u| rows(u)).collect::<Vec<_>>(),
    })
}

pub fn run(args: SolveArgs, cfg: &Config) -> CliResult {
    let case = match &args.case {
        Some(path) => {
            let text = read_input(path)?;
            Case::parse_for(&text, true, &cfg.scenario.mpc)
                .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?
        }
        None => Case::fixed_start(),
    };
    let solution = solve_case(cfg, &case, args.repeat as usize, &args.sensitivities)
        .map_err(|e| experiment_error(e, |_| None))?;
    let report = solution.report;
    let solve_ms = solution.solve_ms;
    let x: Vec<&[f64]> = solution.states.iter().map(|v| v.as_slice()).collect();
    let u: Vec<&[f64]> = solution.inputs.iter().map(|v| v.as_slice()).collect();
    if args.json {
        let t = &report.timing;
        let out = serde_json::json!({
            "status": report.status.as_str(),
            "objective": report.objective,
            "iterations": report.iterations,
            "solve_ms": solve_ms,
            "u0": solution.inputs[0].as_slice(),
            "x": x,
            "u": u,
            "kkt": report.kkt,
            "timing_ms": {
                "derivatives": t.derivatives.as_secs_f64() * 1e3,
                "linear_algebra": t.linear_algebra.as_secs_f64() * 1e3,
                "line_search": t.line_search.as_secs_f64() * 1e3,
                "total": t.total.as_secs_f64() * 1e3,
            },
            "case": case.to_json(),
            "config": cfg.to_toml(),
        });
        let mut out = out;
        if let Some(sens) = &solution.sensitivity {
            let groups: serde_json::Map<String, serde_json::Value> = sens
                .groups
                .iter()
                .map(|g| (g.name.as_str().to_string(), group_json(g)))
                .collect();
            out["sensitivity"] = groups.into();
            out["sensitivity_info"] = serde_json::json!({
                "barrier": sens.info.barrier,
                "active_bounds": sens.info.active_bounds,
                "weakly_active_bounds": sens.info.weakly_active_bounds,
                "ms": sens.ms,
            });
        }
        println!("{out}");
    } else {
        let mode = match case.mode {
            Mode::High => "High-MPC",
            Mode::Standard => "standard MPC",
        };
        println!("{mode}, t_tra = {} s", case.t_tra);
        println!("status      {}", report.status.as_str());
        println!("objective   {:.8}", report.objective);
        println!("iterations  {}", report.iterations);
        println!(
            "KKT         stationarity {:.1e}, defects {:.1e}, complementarity {:.1e}",
            report.kkt.stationarity, report.kkt.defects, report.kkt.complementarity
        );
        println!("solve time  {solve_ms:.3} ms (median of {})", args.repeat);
        let u0 = solution.inputs[0];
        println!(
            "u0          c = {:.5} m/s², ω = ({:.5}, {:.5}, {:.5}) rad/s",
            u0[0], u0[1], u0[2], u0[3]
        );
        let xh = solution.states[solution.states.len() - 1];
        println!(
            "x_H         p = ({:.3}, {:.3}, {:.3}) m",
            xh[0], xh[1], xh[2]
        );
        if let Some(sens) = &solution.sensitivity {
            println!(
                "sensitivities ({:.3} ms; at barrier μ = {:.0e}, {} inputs held at a bound, {} weakly active)",
                sens.ms, sens.info.barrier, sens.info.active_bounds, sens.info.weakly_active_bounds
            );
            for g in &sens.groups {
                let labels: Vec<String> = match g.name {
                    SensitivityName::InitialState => (0..10).map(|i| format!("x0[{i}]")).collect(),
                    SensitivityName::Gate => vec!["theta".into(), "theta_dot".into()],
                    n => vec![n.as_str().into()],
                };
                for (j, label) in labels.iter().enumerate() {
                    let du0: Vec<String> = g.inputs[0]
                        .iter()
                        .map(|c| format!("{:+.4e}", c[j]))
                        .collect();
                    println!(
                        "  d/d{label:<10} dJ* {:+.6e}   du0 [{}]",
                        g.objective[j],
                        du0.join(", ")
                    );
                }
            }
        }
    }
    Ok(())
}
