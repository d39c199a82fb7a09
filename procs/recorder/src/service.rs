//! The services a recording can hold, and the numbers that name them in a record.

use shared_types::services::{
    CELL_EVENTS, DETECTIONS, ESTIMATES, FRAMES_SERVICE, GRIPPER, HEARTBEATS, MEASUREMENTS,
    ROBOT_STATE, TRUTH,
};

/// A recorded service. The number is part of the file format: never renumber one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u16)]
pub enum ServiceId {
    /// Camera frames: a `FrameHeader` followed by the pixels.
    Frames = 1,
    /// `Detection`s.
    Detections = 2,
    /// `BallEstimate`s.
    Estimates = 3,
    /// `BallMeasurement`s.
    Measurements = 4,
    /// `Heartbeat`s.
    Heartbeats = 5,
    /// `RobotState`s.
    RobotState = 6,
    /// `GripperCommand`s.
    Gripper = 7,
    /// `CellTruth`, the simulated cell's ground truth.
    Truth = 8,
    /// `CellEvent`s: throws released and their outcomes.
    CellEvents = 9,
}

/// A service number or name that no [`ServiceId`] has.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown service {what}; known: {known}", known = ServiceId::names())]
pub struct UnknownService {
    /// The number or name given.
    pub what: String,
}

impl ServiceId {
    /// Every service, in number order.
    pub const ALL: [ServiceId; 9] = [
        ServiceId::Frames,
        ServiceId::Detections,
        ServiceId::Estimates,
        ServiceId::Measurements,
        ServiceId::Heartbeats,
        ServiceId::RobotState,
        ServiceId::Gripper,
        ServiceId::Truth,
        ServiceId::CellEvents,
    ];

    /// The short name used on the command line (`frames`, `robot_state`, …).
    pub fn name(self) -> &'static str {
        match self {
            ServiceId::Frames => "frames",
            ServiceId::Detections => "detections",
            ServiceId::Estimates => "estimates",
            ServiceId::Measurements => "measurements",
            ServiceId::Heartbeats => "heartbeats",
            ServiceId::RobotState => "robot_state",
            ServiceId::Gripper => "gripper",
            ServiceId::Truth => "truth",
            ServiceId::CellEvents => "cell_events",
        }
    }

    /// The bus service name inside the domain.
    pub fn bus_name(self) -> &'static str {
        match self {
            ServiceId::Frames => FRAMES_SERVICE,
            ServiceId::Detections => DETECTIONS.name,
            ServiceId::Estimates => ESTIMATES.name,
            ServiceId::Measurements => MEASUREMENTS.name,
            ServiceId::Heartbeats => HEARTBEATS.name,
            ServiceId::RobotState => ROBOT_STATE.name,
            ServiceId::Gripper => GRIPPER.name,
            ServiceId::Truth => TRUTH.name,
            ServiceId::CellEvents => CELL_EVENTS.name,
        }
    }

    fn names() -> String {
        Self::ALL.map(Self::name).join(", ")
    }

    /// Parses a comma-separated list of short names (`frames,detections`); `all` means every
    /// service.
    pub fn parse_list(list: &str) -> Result<Vec<ServiceId>, UnknownService> {
        if list.trim() == "all" {
            return Ok(Self::ALL.to_vec());
        }
        let mut services = Vec::new();
        for name in list.split(',').map(str::trim).filter(|n| !n.is_empty()) {
            let service: ServiceId = name.parse()?;
            if !services.contains(&service) {
                services.push(service);
            }
        }
        Ok(services)
    }
}

impl TryFrom<u16> for ServiceId {
    type Error = UnknownService;
    fn try_from(number: u16) -> Result<Self, UnknownService> {
        Self::ALL
            .into_iter()
            .find(|s| *s as u16 == number)
            .ok_or_else(|| UnknownService {
                what: format!("number {number}"),
            })
    }
}

impl core::str::FromStr for ServiceId {
    type Err = UnknownService;
    fn from_str(name: &str) -> Result<Self, UnknownService> {
        Self::ALL
            .into_iter()
            .find(|s| s.name() == name)
            .ok_or_else(|| UnknownService {
                what: format!("{name:?}"),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_service_round_trips_through_its_number_and_its_name() {
        for service in ServiceId::ALL {
            assert_eq!(ServiceId::try_from(service as u16), Ok(service));
            assert_eq!(service.name().parse::<ServiceId>(), Ok(service));
        }
        assert!(ServiceId::try_from(0).is_err());
        assert!(ServiceId::try_from(10).is_err());
    }

    #[test]
    fn a_service_list_parses_and_an_unknown_name_is_named_with_the_known_ones() {
        assert_eq!(
            ServiceId::parse_list("frames, detections,frames"),
            Ok(vec![ServiceId::Frames, ServiceId::Detections])
        );
        assert_eq!(ServiceId::parse_list("all").unwrap().len(), 9);
        let error = ServiceId::parse_list("frames,pixels").unwrap_err();
        assert!(error.to_string().contains("\"pixels\""), "{error}");
        assert!(error.to_string().contains("robot_state"), "{error}");
    }
}
