//! The API's words for a session's kind and its place in its life, as
//! views, the store's records and the metrics' labels write them.

/// The two kinds of session.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Fed by clients (HTTP batches, producer WebSockets).
    Estimator,
    /// Fed by the server's own HTS simulator.
    Simulation,
}

impl Kind {
    /// `"estimator"` or `"simulation"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::Estimator => "estimator",
            Kind::Simulation => "simulation",
        }
    }

    /// The kind named `s` (as [`Kind::as_str`] writes it).
    pub fn parse(s: &str) -> Option<Self> {
        [Kind::Estimator, Kind::Simulation]
            .into_iter()
            .find(|k| k.as_str() == s)
    }
}

/// Where a session is in its life.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Status {
    /// Accepting samples (estimator) or simulating (simulation).
    Running = 0,
    /// The simulation ran to its end.
    Finished = 1,
    /// The simulated vehicle fell over and the run stopped.
    Fallen = 2,
    /// The server restarted during the simulation's run (it is not resumed).
    Interrupted = 3,
}

impl Status {
    /// `"running"`, `"finished"`, `"fallen"` or `"interrupted"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Running => "running",
            Status::Finished => "finished",
            Status::Fallen => "fallen",
            Status::Interrupted => "interrupted",
        }
    }

    /// The status named `s` (as [`Status::as_str`] writes it).
    pub fn parse(s: &str) -> Option<Self> {
        [
            Status::Running,
            Status::Finished,
            Status::Fallen,
            Status::Interrupted,
        ]
        .into_iter()
        .find(|x| x.as_str() == s)
    }
}
