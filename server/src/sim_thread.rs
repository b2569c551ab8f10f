//! Long-lived simulation threads, one per worker.
//!
//! A simulation is CPU-bound for tens of milliseconds to hours, so it must not run on the async
//! runtime's threads. Each worker owns one OS thread for its whole life rather than borrowing one
//! from `spawn_blocking` per job: the thread keeps its caches and its place in the scheduler, and it
//! can run at a lower priority (a higher nice value) than the runtime, so that on a machine with as
//! many simulations as cores an HTTP request still gets a core the moment it arrives. The
//! simulations lose nothing by it: they take whatever CPU the requests leave, which is nearly all.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::mpsc;

type Task = Box<dyn FnOnce() + Send>;

/// Why [`SimThread::run`] returned no value.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SimError {
    /// The task panicked; the message is the panic's.
    #[error("the simulation panicked: {0}")]
    Panicked(String),
    /// The thread is gone (it cannot be, short of a bug: tasks run inside `catch_unwind`).
    #[error("the simulation thread has exited")]
    Exited,
}

/// One simulation thread; work is handed to it with [`SimThread::run`]. Dropping the handle lets
/// the thread finish its current task and exit.
#[derive(Debug)]
pub struct SimThread {
    tx: mpsc::Sender<Task>,
}

impl SimThread {
    /// Start thread `seasim-sim-{index}` at niceness `nice` (Linux; elsewhere the priority is left
    /// as it is). A nice value the process may not take is logged and the thread runs at the
    /// default priority.
    pub fn spawn(index: usize, nice: i32) -> std::io::Result<Self> {
        let (tx, rx) = mpsc::channel::<Task>();
        std::thread::Builder::new()
            .name(format!("seasim-sim-{index}"))
            .spawn(move || {
                set_nice(nice);
                while let Ok(task) = rx.recv() {
                    task();
                }
            })?;
        Ok(Self { tx })
    }

    /// Run `f` on the thread and wait for it without blocking the runtime. A panic inside `f` comes
    /// back as [`SimError::Panicked`] with the panic's message, and the thread lives on for the
    /// next task.
    pub async fn run<T, F>(&self, f: F) -> Result<T, SimError>
    where
        T: Send + 'static,
        F: FnOnce() -> T + Send + 'static,
    {
        let (done, result) = tokio::sync::oneshot::channel();
        let task: Task = Box::new(move || {
            let r =
                catch_unwind(AssertUnwindSafe(f)).map_err(|p| SimError::Panicked(panic_message(p)));
            let _ = done.send(r);
        });
        self.tx.send(task).map_err(|_| SimError::Exited)?;
        result.await.map_err(|_| SimError::Exited)?
    }
}

/// The message of a caught panic.
fn panic_message(p: Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

#[cfg(target_os = "linux")]
fn set_nice(nice: i32) {
    if nice == 0 {
        return;
    }
    // On Linux the nice value belongs to the thread: PRIO_PROCESS with a thread id sets this
    // thread's alone. Raising it needs no privilege.
    let tid = rustix::thread::gettid();
    if let Err(e) = rustix::process::setpriority_process(Some(tid), nice) {
        tracing::warn!(nice, error = %e, "could not set the simulation thread's nice value");
    }
}

#[cfg(not(target_os = "linux"))]
fn set_nice(_nice: i32) {}

/// The calling thread's nice value (Linux), for tests.
#[cfg(target_os = "linux")]
pub fn current_nice() -> i32 {
    rustix::process::getpriority_process(Some(rustix::thread::gettid())).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn runs_tasks_and_survives_a_panic() {
        let t = SimThread::spawn(0, 0).unwrap();
        assert_eq!(t.run(|| 2 + 2).await, Ok(4));
        let e = t
            .run(|| -> i32 { panic!("boom in a simulation") })
            .await
            .unwrap_err();
        assert_eq!(e, SimError::Panicked("boom in a simulation".into()));
        let name = t
            .run(|| std::thread::current().name().map(str::to_string))
            .await
            .unwrap();
        assert_eq!(name.as_deref(), Some("seasim-sim-0"));
    }

    #[cfg(target_os = "linux")]
    #[tokio::test]
    async fn the_thread_runs_at_the_asked_nice_value_and_the_caller_does_not() {
        let before = current_nice();
        let t = SimThread::spawn(1, 7).unwrap();
        let inside = t.run(current_nice).await.unwrap();
        // Nice values are absolute; only a privileged process may lower its own.
        if before <= 7 {
            assert_eq!(inside, 7);
        }
        assert_eq!(current_nice(), before);
    }
}
