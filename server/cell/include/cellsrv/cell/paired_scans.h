#pragma once

// Paired scans: every laser profile with the robot pose latched at its exposure.
//
// The scanner's trigger output drives the robot's position latch, so profile N and latched pose N
// stand for the same instant (the profile's mid-exposure). The two travel separately: the profile
// over the scanner's link (readable within a few ms of the exposure), the pose over the
// controller's latch link, 0.2 to 1 s late and later on a latency spike or while the link is down
// (robot.h). PairedScans joins them by trigger sequence number and hands the pairs to every reader
// (calibration, teaching, the SensorService.StreamScan stream) in sequence order.
//
// It is the cell's ONLY caller of ProfileScanner::ReadProfiles and Robot::ReadLatchedPoses: both
// drain a buffer, so a second caller would steal data from it. Software-triggered profiles
// (ProfileScanner::Snapshot) never reach the scanner's buffer but do latch a pose: whoever takes a
// snapshot hands it in with AddSnapshot.
//
// Pairing, in order:
// - Samples are emitted strictly in increasing profile sequence. A profile waits at the head until
//   its pose arrives or `pose_timeout` has passed on the cell clock since its mid-exposure; later
//   profiles queue behind it (so one late pose holds back the stream, it never reorders it).
// - A profile whose pose did not arrive within `pose_timeout` is emitted UNPAIRED (pose nullopt)
//   and counted; it is never given another profile's pose. It is judged at the first poll after
//   its deadline, against the cell clock as read BEFORE that poll drains the latch buffer: a slow
//   pump (a loaded machine, a simulated clock running flat out) delays samples but never turns a
//   pose that arrived within the bound into an unpaired sample (and a pose that arrives after
//   the bound but before that poll is still paired). While ReadLatchedPoses fails, no profile is
//   given up (they queue in memory until it works again).
// - A pose that arrives after its profile was emitted unpaired is dropped and counted
//   (late_poses_dropped). A pose whose profile never came (lost by the scanner's buffer, or a
//   snapshot not handed in) is dropped and counted (poses_without_profile) once a later profile is
//   emitted.
// - A gap in the emitted sequence numbers is upstream: profiles the scanner dropped from its
//   buffer (counted in profiles_lost_by_scanner; SimProfileScanner holds 100000, i.e. 25 s at
//   4 kHz, and the pump drains it every poll_period) or snapshots not handed in.
//
// Readers: each Reader sees every sample emitted after it was opened, in order, without gaps. The
// last `capacity` samples are kept; a reader that falls further behind than that gets
// Error(kResourceExhausted, "SCAN_READER_BEHIND") instead of a silent gap, and keeps getting it
// (open a new reader to go on). Memory: a 1280-point profile takes about 27 kB, so a full buffer
// of the default capacity holds about 220 MB.
//
// Time: pose_timeout and every CellTime are on the cell clock. The pump and the blocking reads
// wait in WALL time (steady_clock): waiting on a paused simulated clock would step it. In stepped
// mode (sim::SimClock without StartRealTime) someone else must step the clock for poses to arrive.
//
// Threading: every method may be called from any thread. The pump is one thread of its own
// (Start/Stop); reads block only the calling thread. Driver errors in the pump (e.g. a driver not
// configured yet) are logged and counted, never thrown; the pump retries on the next poll.

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

#include "cellsrv/drivers/clock.h"
#include "cellsrv/drivers/profile_scanner.h"
#include "cellsrv/drivers/robot.h"

namespace cellsrv {

/// One profile and the pose latched at its mid-exposure.
struct ScanSample {
  Profile profile;
  /// The latched pose with `pose->sequence == profile.sequence` (T_base_wrist is the nominal
  /// forward kinematics of the encoder joints at the trigger, as the controller reports it;
  /// T_base_tool uses the tool active then); nullopt when it did not arrive within
  /// PairedScansSettings::pose_timeout.
  std::optional<LatchedPose> pose;
};

struct PairedScansSettings {
  /// [cell time] How long after its mid-exposure a profile waits for its latched pose. Longer
  /// than the worst link latency expected (spikes of a few seconds); > 0.
  CellDuration pose_timeout = std::chrono::seconds(5);
  /// Samples kept for readers (and WaitForSequence); > 0. 8192 is 41 s at 200 Hz, 2 s at 4 kHz.
  std::size_t capacity = 8192;
  /// [wall time] How often the pump drains the drivers; > 0.
  std::chrono::milliseconds poll_period{2};
};

/// Counters since construction, and the queue now.
struct PairedScansStats {
  std::uint64_t paired = 0;    ///< Samples emitted with their pose.
  std::uint64_t unpaired = 0;  ///< Samples emitted without: the pose did not arrive in time.
  std::uint64_t late_poses_dropped = 0;     ///< Poses that arrived after their profile gave up.
  std::uint64_t poses_without_profile = 0;  ///< Poses whose profile never came.
  /// Profiles the scanner dropped from its full buffer (ProfileScanner::dropped_profiles()).
  std::uint64_t profiles_lost_by_scanner = 0;
  std::uint64_t driver_read_errors = 0;  ///< Failed ReadProfiles/ReadLatchedPoses calls.
  /// Profiles read, waiting for their pose (or behind one that waits).
  std::size_t pending_profiles = 0;
  /// The most profiles pending at once (a late pose holds back every profile behind it).
  std::size_t max_pending_profiles = 0;
  /// [cell time] Longest delay seen from a pose's trigger to the poll that read it: the link
  /// latency plus the pump's lag (one poll, more on a loaded machine or a simulated clock
  /// running faster than real time).
  CellDuration max_pose_delay{0};
  /// Sequence of the last sample emitted, 0 before the first.
  std::uint64_t last_sequence = 0;
};

class PairedScans {
 public:
  /// `scanner`, `robot` and `clock` must outlive this object. Does not start the pump. Throws
  /// Error(kInvalidArgument) naming the setting for invalid settings.
  PairedScans(ProfileScanner& scanner, Robot& robot, Clock& clock,
              PairedScansSettings settings = {});
  /// Stops the pump. Readers must not be used afterwards.
  ~PairedScans();
  PairedScans(const PairedScans&) = delete;
  PairedScans& operator=(const PairedScans&) = delete;

  /// Starts the pump thread (no-op if it runs). Profiles already in the scanner's buffer are
  /// paired too.
  void Start();
  /// Stops and joins the pump (no-op if stopped). Pending profiles stay pending; emitted samples
  /// stay readable; blocked readers return at their deadlines.
  void Stop();

  /// Hands in a software-triggered profile (ProfileScanner::Snapshot). Hand snapshots in before
  /// any later profile is emitted, i.e. right after Snapshot() returns and before free-running
  /// starts again. Throws Error(kInvalidArgument, "SCAN_SEQUENCE_OUT_OF_ORDER") for a sequence
  /// that was already emitted or is already pending.
  void AddSnapshot(Profile profile);

  /// A cursor over the emitted samples. Cheap to copy (a copy reads on independently from the
  /// same position); must not outlive its PairedScans.
  class Reader {
   public:
    /// Blocks until at least one sample is available or `deadline` passes, then returns up to
    /// `max_count` samples in sequence order (empty at the deadline). Throws
    /// Error(kResourceExhausted, "SCAN_READER_BEHIND") when samples this reader has not read were
    /// already dropped from the buffer (and on every call after that), and
    /// Error(kInvalidArgument) for max_count == 0.
    std::vector<ScanSample> Read(std::size_t max_count,
                                 std::chrono::steady_clock::time_point deadline);
    /// Samples emitted but not read yet (they may already be dropped).
    std::uint64_t backlog() const;

   private:
    friend class PairedScans;
    Reader(PairedScans& scans, std::uint64_t next) : scans_(&scans), next_(next) {}
    PairedScans* scans_;
    std::uint64_t next_;  // index of the next sample to read
    bool behind_ = false;
  };
  /// A reader of every sample emitted from now on.
  Reader OpenReader();

  /// Stop-and-look: the sample of `sequence`, waiting until `deadline` for it to be emitted;
  /// nullopt at the deadline. Throws Error(kNotFound, "SCAN_SAMPLE_NOT_FOUND") when a later
  /// sequence was emitted but this one is not kept (never received, or dropped from the buffer).
  std::optional<ScanSample> WaitForSequence(std::uint64_t sequence,
                                            std::chrono::steady_clock::time_point deadline);

  PairedScansStats stats() const;
  const PairedScansSettings& settings() const { return settings_; }

 private:
  using SamplePtr = std::shared_ptr<const ScanSample>;

  void Run();
  void Poll();
  // The private methods below expect mutex_ held.
  bool InsertPending(Profile profile);  // false: that sequence is pending already
  void IngestPose(const LatchedPose& pose, CellTime read_at);
  void EmitReady(std::optional<CellTime> poses_known_through);
  void Emit(Profile profile, std::optional<LatchedPose> pose);
  void DropPosesBefore(std::uint64_t sequence);

  ProfileScanner& scanner_;
  Robot& robot_;
  Clock& clock_;
  const PairedScansSettings settings_;
  const std::uint64_t scanner_dropped_at_start_;

  std::mutex run_mutex_;  // serialises Start/Stop; guards thread_
  std::thread thread_;

  mutable std::mutex mutex_;    // guards everything below
  std::condition_variable cv_;  // a sample was emitted, or stop_ was set
  bool stop_ = false;
  std::deque<Profile> pending_;                  // by sequence, ascending
  std::map<std::uint64_t, LatchedPose> poses_;   // arrived, profile not emitted yet
  std::deque<std::uint64_t> unpaired_awaiting_;  // emitted unpaired; their poses may come late
  std::deque<SamplePtr> samples_;                // the last `capacity` emitted
  std::uint64_t first_index_ = 0;                // index of samples_.front()
  std::uint64_t emitted_ = 0;                    // samples emitted (index of the next)
  PairedScansStats stats_;
  bool logged_read_error_ = false;
  bool in_unpaired_run_ = false;
};

}  // namespace cellsrv
