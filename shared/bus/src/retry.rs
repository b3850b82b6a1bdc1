//! Retries of the transient failures of opening a service while other processes create or
//! remove the same service at the same moment.

use std::time::{Duration, Instant};

use iceoryx2::service::builder::event::EventOpenOrCreateError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError;

/// How long opening a service keeps retrying a race with other processes.
const OPEN_RETRY_FOR: Duration = Duration::from_secs(10);

/// Calls `open` until it succeeds, fails for good, or [`OPEN_RETRY_FOR`] passes.
///
/// iceoryx2's `open_or_create` tries to open, then to create, and gives up after about a second
/// when another process keeps creating or removing the same service at the same moment. With
/// hundreds of processes starting at once that happens (measured: a 256-vehicle swarm's mocap
/// exited with `DoesNotExist`); these races end when the other process finishes, so they are
/// retried with a growing pause (1 ms to 50 ms).
pub(crate) fn retry_transient<T, E>(
    mut open: impl FnMut() -> Result<T, E>,
    transient: impl Fn(&E) -> bool,
) -> Result<T, E> {
    let deadline = Instant::now() + OPEN_RETRY_FOR;
    let mut pause = Duration::from_millis(1);
    loop {
        match open() {
            Err(e) if transient(&e) && Instant::now() < deadline => {
                std::thread::sleep(pause);
                pause = (pause * 2).min(Duration::from_millis(50));
            }
            result => return result,
        }
    }
}

/// True for the failures of opening or creating an event service that end when another
/// process finishes creating or removing it.
pub(crate) fn event_open_is_transient(e: &EventOpenOrCreateError) -> bool {
    use iceoryx2::service::builder::event::{EventCreateError as C, EventOpenError as O};
    matches!(
        e,
        EventOpenOrCreateError::SystemInFlux
            | EventOpenOrCreateError::EventOpenError(
                O::DoesNotExist | O::HangsInCreation | O::Interrupt
            )
            | EventOpenOrCreateError::EventCreateError(
                C::AlreadyExists | C::IsBeingCreatedByAnotherInstance | C::Interrupt
            )
    )
}

/// True for the failures of opening or creating a publish-subscribe service that end when
/// another process finishes creating or removing it.
pub(crate) fn pubsub_open_is_transient(e: &PublishSubscribeOpenOrCreateError) -> bool {
    use iceoryx2::service::builder::publish_subscribe::{
        PublishSubscribeCreateError as C, PublishSubscribeOpenError as O,
    };
    matches!(
        e,
        PublishSubscribeOpenOrCreateError::SystemInFlux
            | PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
                O::DoesNotExist | O::HangsInCreation | O::Interrupt
            )
            | PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(
                C::AlreadyExists
                    | C::IsBeingCreatedByAnotherInstance
                    | C::HangsInCreation
                    | C::Interrupt
            )
    )
}
