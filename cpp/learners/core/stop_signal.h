// Preemption: SIGTERM and SIGINT ask a run to stop at its next safe point (ReTRy: the end of the
// chunk being collected; imitation: at once, back to its last iteration's checkpoint), leave a
// checkpoint its --resume continues bit for bit, and return; the binaries then exit with
// kStoppedExitCode. A second SIGTERM or SIGINT ends the process at once (checkpoints are written
// through a rename, so even that leaves the previous checkpoint whole). SIGUSR1 asks the same
// stop but never ends the process: it is the parent-death signal the Ray backend sets
// (PR_SET_PDEATHSIG), which the kernel sends again as each thread of the dying parent exits.
#pragma once

namespace critiq {

constexpr int kStoppedExitCode = 75;  // EX_TEMPFAIL: stopped by a signal, resume with --resume DIR

// The handlers for SIGTERM, SIGINT and SIGUSR1 (the binaries install them; the library only polls).
void InstallStopHandlers();
bool StopRequested();
// The signal that asked (0: none, or RequestStop without one).
int StopSignal();
// What the handlers do; for tests, which also clear it between runs.
void RequestStop(int signal = 0);
void ClearStop();

}  // namespace critiq
