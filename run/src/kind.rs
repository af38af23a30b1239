//! The labeler kinds: who answers a preference.

/// Who answered a preference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LabelerKind {
    /// Synthetic oracle, z in {1, 0, 0.5} (RLHP).
    Oracle,
    /// Scaled synthetic oracle, Algorithm 1 (RLHPS).
    Scaled,
    /// A person in the browser.
    Human,
    /// The human-demonstration estimator (RLHPS with Demo).
    Estimator,
}

impl LabelerKind {
    /// All kinds, in wire-id order.
    pub const ALL: [LabelerKind; 4] = [
        LabelerKind::Oracle,
        LabelerKind::Scaled,
        LabelerKind::Human,
        LabelerKind::Estimator,
    ];

    /// Lower-case name (database and command line).
    pub fn name(self) -> &'static str {
        match self {
            LabelerKind::Oracle => "oracle",
            LabelerKind::Scaled => "scaled",
            LabelerKind::Human => "human",
            LabelerKind::Estimator => "estimator",
        }
    }

    /// Wire id.
    pub fn id(self) -> u32 {
        self as u32
    }

    /// From a wire id.
    pub fn from_id(id: u32) -> Option<Self> {
        Self::ALL.get(id as usize).copied()
    }
}
