//! The sizes of a reproduction, for either task: how much the collection collects, the
//! training and evaluation sizes, and the search stage's (re-exported by
//! [`super::reproduce`], whose stages and the track's both read them).

/// How much a reproduction's collection collects.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum CollectionSize {
    /// Samples (the single gate's).
    #[serde(rename = "samples")]
    Samples(usize),
    /// Episodes of the teacher (a track's: it searches at every step).
    #[serde(rename = "collect_episodes")]
    Episodes(usize),
}

impl CollectionSize {
    /// The samples or episodes.
    pub fn count(&self) -> usize {
        match *self {
            Self::Samples(n) | Self::Episodes(n) => n,
        }
    }
}

/// The size of a reproduction's search stage.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(untagged)]
pub enum SearchScale {
    /// The single gate's: seeds per learning curve.
    LearningCurves {
        /// Seeds per learning curve.
        curve_seeds: u64,
    },
    /// A track's: seeds of the search comparison, cells per side of the reward landscape.
    Comparison {
        /// Seeds of the search comparison.
        search_seeds: u64,
        /// Cells per side of the reward landscape.
        grid: usize,
    },
}

impl SearchScale {
    /// Seeds per learning curve, or of the search comparison.
    pub fn seeds(&self) -> u64 {
        match *self {
            Self::LearningCurves { curve_seeds: n }
            | Self::Comparison {
                search_seeds: n, ..
            } => n,
        }
    }

    /// Cells per side of the reward landscape (a track's).
    pub fn grid(&self) -> Option<usize> {
        match *self {
            Self::LearningCurves { .. } => None,
            Self::Comparison { grid, .. } => Some(grid),
        }
    }
}

/// The sizes of a reproduction.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Scale {
    /// The collection's size.
    #[serde(flatten)]
    pub collection: CollectionSize,
    /// Training epochs.
    pub epochs: usize,
    /// Evaluation episodes per controller.
    pub episodes: usize,
    /// Evaluation episodes of `high-search` (the teacher online: slow).
    pub search_episodes: usize,
    /// The search stage's size.
    #[serde(flatten)]
    pub search: SearchScale,
}

impl Scale {
    /// The paper's scale: 40 000 samples, 1000 epochs, 500 episodes (50 for high-search), 7
    /// seeds per learning curve.
    pub const FULL: Scale = Scale {
        collection: CollectionSize::Samples(40_000),
        epochs: 1000,
        episodes: 500,
        search_episodes: 50,
        search: SearchScale::LearningCurves { curve_seeds: 7 },
    };

    /// The reduced scale: 10 000 samples, 1000 epochs, 100 episodes (10 for high-search), 3
    /// seeds per learning curve.
    pub const QUICK: Scale = Scale {
        collection: CollectionSize::Samples(10_000),
        epochs: 1000,
        episodes: 100,
        search_episodes: 10,
        search: SearchScale::LearningCurves { curve_seeds: 3 },
    };

    /// A track's full scale: 64 collection episodes, 1000 epochs, 500 evaluation episodes (20
    /// for high-search), 5 search seeds, a 31 × 31 landscape.
    pub const TRACK_FULL: Scale = Scale {
        collection: CollectionSize::Episodes(64),
        epochs: 1000,
        episodes: 500,
        search_episodes: 20,
        search: SearchScale::Comparison {
            search_seeds: 5,
            grid: 31,
        },
    };

    /// A track's reduced scale: 12 collection episodes, 300 epochs, 100 evaluation episodes (4
    /// for high-search), 3 search seeds, a 15 × 15 landscape.
    pub const TRACK_QUICK: Scale = Scale {
        collection: CollectionSize::Episodes(12),
        epochs: 300,
        episodes: 100,
        search_episodes: 4,
        search: SearchScale::Comparison {
            search_seeds: 3,
            grid: 15,
        },
    };
}
