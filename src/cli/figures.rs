//! Figures of the commands (placeholder until the plot module lands).

use super::search::Plan;
use super::CliError;
use highmpc::policy::{SearchResult, SearchSettings};
use highmpc::task::{Case, DecisionKind, GateMpc, RewardKind};
use std::path::Path;

#[allow(clippy::too_many_arguments)]
pub fn search_figures(
    _dir: &Path,
    _mpc: &GateMpc,
    _case: &Case,
    _settings: &SearchSettings,
    _reward: RewardKind,
    _decision: DecisionKind,
    _result: &SearchResult,
    _plans: &[Plan],
    _t_tra: f64,
) -> Result<(), CliError> {
    Err(CliError::internal("figures are not available yet"))
}
