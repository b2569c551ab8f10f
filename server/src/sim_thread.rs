//! Long-lived simulation threads, one per worker.
//!
//! A simulation is CPU-bound for tens of milliseconds to hours, so it must not run on the async
//! runtime's threads. Each worker owns one OS thread for its whole life rather than borrowing one
//! from `spawn_blocking` per job: the thread keeps its caches and its place in the scheduler, and it
//! can run below the runtime's priority, so that on a machine with as many simulations as cores an
//! HTTP request or a store write gets a core ahead of them. The simulations lose nothing by it:
//! they take whatever CPU the requests leave, which is nearly all.
//!
//! Linux offers two ways down, chosen by [`Priority`]: a nice value under the normal policy (the
//! default, nice 10), under which a woken thread may wait up to a scheduler slice (milliseconds)
//! for a simulation to yield the core, and the `SCHED_IDLE` policy, under which any other runnable
//! thread preempts a simulation at once. A job's end is stored in round trips to the database's
//! thread, each such a wake-up: in a 300-job load benchmark run with temporary timing, 17 job ends
//! took over 3 ms to store under `SCHED_IDLE` against 73 at nice 10, but the simulations'
//! throughput was no better, so it is an option, not the default.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::mpsc;

type Task = Box<dyn FnOnce() + Send>;

/// How the simulation threads are scheduled (Linux; elsewhere they run at the default priority).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum WorkerPolicy {
    /// `SCHED_IDLE`: a simulation runs only when no other thread of the machine wants the core.
    Idle,
    /// The normal policy at the configured nice value.
    #[default]
    Normal,
}

/// A simulation thread's scheduling: the policy and, under [`WorkerPolicy::Normal`], the nice
/// value (0-19; `SCHED_IDLE` has none).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Priority {
    /// The policy.
    pub policy: WorkerPolicy,
    /// The nice value under the normal policy.
    pub nice: i32,
}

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
    /// Start thread `seasim-sim-{index}` at `priority` (Linux; elsewhere the priority is left as
    /// it is). A priority the process may not take is logged and the thread runs at the default
    /// priority.
    pub fn spawn(index: usize, priority: Priority) -> std::io::Result<Self> {
        let (tx, rx) = mpsc::channel::<Task>();
        std::thread::Builder::new()
            .name(format!("seasim-sim-{index}"))
            .spawn(move || {
                set_priority(priority);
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
        .map(std::string::ToString::to_string)
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

#[cfg(target_os = "linux")]
fn set_priority(priority: Priority) {
    use thread_priority::unix::{
        NormalThreadSchedulePolicy, ThreadSchedulePolicy, set_thread_priority_and_policy,
        thread_native_id,
    };
    match priority.policy {
        WorkerPolicy::Idle => {
            // Lowering the policy to SCHED_IDLE needs no privilege.
            let idle = ThreadSchedulePolicy::Normal(NormalThreadSchedulePolicy::Idle);
            if let Err(e) = set_thread_priority_and_policy(
                thread_native_id(),
                thread_priority::ThreadPriority::Min,
                idle,
            ) {
                tracing::warn!(error = ?e, "could not put the simulation thread under SCHED_IDLE");
            }
        }
        WorkerPolicy::Normal if priority.nice != 0 => {
            // On Linux the nice value belongs to the thread: PRIO_PROCESS with a thread id sets
            // this thread's alone. Raising it needs no privilege.
            let tid = rustix::thread::gettid();
            if let Err(e) = rustix::process::setpriority_process(Some(tid), priority.nice) {
                tracing::warn!(nice = priority.nice, error = %e, "could not set the simulation thread's nice value");
            }
        }
        WorkerPolicy::Normal => {}
    }
}

#[cfg(not(target_os = "linux"))]
fn set_priority(_priority: Priority) {}

/// Whether the calling thread runs under `SCHED_IDLE` (Linux), for tests.
#[cfg(target_os = "linux")]
pub fn current_is_idle() -> bool {
    use thread_priority::unix::{NormalThreadSchedulePolicy, ThreadSchedulePolicy};
    matches!(
        thread_priority::unix::thread_schedule_policy(),
        Ok(ThreadSchedulePolicy::Normal(
            NormalThreadSchedulePolicy::Idle
        ))
    )
}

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
        let normal = Priority {
            policy: WorkerPolicy::Normal,
            nice: 0,
        };
        let t = SimThread::spawn(0, normal).unwrap();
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
        let niced = Priority {
            policy: WorkerPolicy::Normal,
            nice: 7,
        };
        let t = SimThread::spawn(1, niced).unwrap();
        let (inside, idle) = t.run(|| (current_nice(), current_is_idle())).await.unwrap();
        // Nice values are absolute; only a privileged process may lower its own.
        if before <= 7 {
            assert_eq!(inside, 7);
        }
        assert!(!idle);
        assert_eq!(current_nice(), before);
        assert!(!current_is_idle());
    }

    #[cfg(target_os = "linux")]
    #[tokio::test]
    async fn an_idle_thread_runs_under_sched_idle_and_the_caller_does_not() {
        let idle = Priority {
            policy: WorkerPolicy::Idle,
            nice: 10,
        };
        let t = SimThread::spawn(2, idle).unwrap();
        assert!(t.run(current_is_idle).await.unwrap());
        assert!(!current_is_idle());
        // The thread lives on under the same policy for the next task.
        assert!(t.run(current_is_idle).await.unwrap());
    }
}
