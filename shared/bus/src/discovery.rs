//! Discovery: which vehicles have topics in a swarm, from iceoryx2's listing of the services
//! in the swarm's namespace.

use core::fmt;

use iceoryx2::config::Config;
use iceoryx2::prelude::{CallbackProgression, ipc};
use iceoryx2::service::Service as _;
use iceoryx2::service::ServiceListError;

use crate::error::Words;
use crate::{Bus, TopicKind, validate_name};

/// Why [`Bus::discover_vehicles`] failed.
#[derive(Debug)]
pub enum DiscoverError {
    /// iceoryx2 could not list the swarm's services.
    List {
        /// The swarm.
        swarm: String,
        /// What iceoryx2 said.
        source: ServiceListError,
    },
}

impl fmt::Display for DiscoverError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::List { swarm, source } => {
                write!(
                    f,
                    "cannot list the services of swarm {swarm:?}: {}",
                    Words(source)
                )
            }
        }
    }
}

impl std::error::Error for DiscoverError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::List { source, .. } => Some(source),
        }
    }
}

impl Bus {
    /// The vehicles that have a `kind` topic in this swarm, sorted, from iceoryx2's service
    /// listing (so a process sees vehicles that appear after it started; call it now and then).
    ///
    /// A topic exists while any process holds it open (publisher or subscriber), and a dead
    /// process's topics until its node is cleaned up: a listed vehicle is not necessarily alive;
    /// judge that by the age of its data. For [`TopicKind::Frame`] this lists [`CLOCK_SOURCE`](crate::CLOCK_SOURCE).
    pub fn discover_vehicles(&self, kind: TopicKind) -> Result<Vec<String>, DiscoverError> {
        Ok(list_topics(self.iceoryx2_config(), self.swarm(), &[kind])?
            .into_iter()
            .map(|(_, vehicle)| vehicle)
            .collect())
    }

    /// The `(kind, vehicle)` pairs of every topic of the given kinds in this swarm, sorted: one
    /// listing of the services for all kinds (see [`Bus::discover_vehicles`]).
    pub fn discover_topics(
        &self,
        kinds: &[TopicKind],
    ) -> Result<Vec<(TopicKind, String)>, DiscoverError> {
        list_topics(self.iceoryx2_config(), self.swarm(), kinds)
    }
}

/// One listing of the services in the namespace of `config`: the `(kind, vehicle)` pairs of
/// `swarm`'s topics of the given kinds, sorted and without duplicates.
pub(crate) fn list_topics(
    config: &Config,
    swarm: &str,
    kinds: &[TopicKind],
) -> Result<Vec<(TopicKind, String)>, DiscoverError> {
    list_topics_counted(config, swarm, kinds).map(|(found, _)| found)
}

/// [`list_topics`], and how many services the listing read (of every kind and swarm).
pub(crate) fn list_topics_counted(
    config: &Config,
    swarm: &str,
    kinds: &[TopicKind],
) -> Result<(Vec<(TopicKind, String)>, usize), DiscoverError> {
    let mut found: Vec<(TopicKind, String)> = Vec::new();
    let mut services = 0usize;
    ipc::Service::list(config, |details| {
        services += 1;
        let name = details.static_details.name().as_str();
        if let Some((vehicle, kind)) = name
            .strip_prefix(swarm)
            .and_then(|rest| rest.strip_prefix('/'))
            .and_then(|rest| rest.rsplit_once('/'))
            && let Ok(kind) = kind.parse::<TopicKind>()
            && kinds.contains(&kind)
            && validate_name(vehicle).is_ok()
        {
            found.push((kind, vehicle.to_string()));
        }
        CallbackProgression::Continue
    })
    .map_err(|source| DiscoverError::List {
        swarm: swarm.to_string(),
        source,
    })?;
    found.sort();
    found.dedup();
    Ok((found, services))
}

#[cfg(test)]
mod tests {
    use std::error::Error as _;

    use super::*;

    #[test]
    fn list_error_is_a_sentence_with_its_cause() {
        let e = DiscoverError::List {
            swarm: "lab".into(),
            source: ServiceListError::InsufficientPermissions,
        };
        assert_eq!(
            e.to_string(),
            "cannot list the services of swarm \"lab\": insufficient permissions"
        );
        assert_eq!(
            e.source()
                .and_then(|s| s.downcast_ref::<ServiceListError>()),
            Some(&ServiceListError::InsufficientPermissions)
        );
    }
}
