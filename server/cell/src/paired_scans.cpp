#include "cellsrv/cell/paired_scans.h"

#include <algorithm>
#include <exception>
#include <iterator>
#include <limits>
#include <string>
#include <utility>

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "cellsrv/cell/errors.h"

namespace cellsrv {
namespace {

const PairedScansSettings& Checked(const PairedScansSettings& s) {
  if (s.pose_timeout <= CellDuration::zero()) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_PAIRED_SCANS_SETTINGS",
                fmt::format("pose_timeout must be > 0, got {} ns", s.pose_timeout.count()),
                "pose_timeout");
  }
  if (s.capacity == 0) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_PAIRED_SCANS_SETTINGS",
                "capacity must be > 0, got 0", "capacity");
  }
  if (s.poll_period <= std::chrono::milliseconds::zero()) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_PAIRED_SCANS_SETTINGS",
                fmt::format("poll_period must be > 0, got {} ms", s.poll_period.count()),
                "poll_period");
  }
  return s;
}

Error OutOfOrder(std::uint64_t sequence, std::uint64_t last_emitted, const char* why) {
  return Error(ErrorCode::kInvalidArgument, "SCAN_SEQUENCE_OUT_OF_ORDER",
               fmt::format("snapshot profile {} handed in {} (last sample emitted: {})", sequence,
                           why, last_emitted),
               "profile.sequence");
}

}  // namespace

PairedScans::PairedScans(ProfileScanner& scanner, Robot& robot, Clock& clock,
                         PairedScansSettings settings)
    : scanner_(scanner),
      robot_(robot),
      clock_(clock),
      settings_(Checked(settings)),
      scanner_dropped_at_start_(scanner.dropped_profiles()) {}

PairedScans::~PairedScans() { Stop(); }

void PairedScans::Start() {
  std::lock_guard run_lock(run_mutex_);
  if (thread_.joinable()) return;
  {
    std::lock_guard lock(mutex_);
    stop_ = false;
  }
  thread_ = std::thread([this] { Run(); });
}

void PairedScans::Stop() {
  std::lock_guard run_lock(run_mutex_);
  if (!thread_.joinable()) return;
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

void PairedScans::Run() {
  std::unique_lock lock(mutex_);
  while (!stop_) {
    lock.unlock();
    Poll();
    lock.lock();
    cv_.wait_for(lock, settings_.poll_period, [this] { return stop_; });
  }
}

void PairedScans::Poll() {
  // The clock first: every pose that arrived by `polled_at` is in the latch buffer now, so a
  // profile is given up only if its pose really had not arrived within the timeout.
  const CellTime polled_at = clock_.now();
  std::vector<LatchedPose> poses;
  std::vector<Profile> profiles;
  std::uint64_t scanner_dropped = 0;
  bool poses_read = false;
  bool profiles_read = false;
  std::string error;
  try {
    poses = robot_.ReadLatchedPoses();
    poses_read = true;
  } catch (const std::exception& e) {
    error = fmt::format("ReadLatchedPoses failed: {}", e.what());
  }
  try {
    profiles = scanner_.ReadProfiles(std::numeric_limits<std::size_t>::max());
    scanner_dropped = scanner_.dropped_profiles();
    profiles_read = true;
  } catch (const std::exception& e) {
    error += fmt::format("{}ReadProfiles failed: {}", error.empty() ? "" : "; ", e.what());
  }
  const CellTime read_at = clock_.now();

  {
    std::lock_guard lock(mutex_);
    const std::uint64_t errors = !poses_read + !profiles_read;
    stats_.driver_read_errors += errors;
    if (errors > 0 && !logged_read_error_) {
      spdlog::warn("paired scans: {} (retrying every poll; logged once until it recovers)", error);
    } else if (errors == 0 && logged_read_error_) {
      spdlog::info("paired scans: driver reads recovered");
    }
    logged_read_error_ = errors > 0;
    if (profiles_read) {
      stats_.profiles_lost_by_scanner = scanner_dropped - scanner_dropped_at_start_;
    }
    for (Profile& profile : profiles) {
      if (profile.sequence <= stats_.last_sequence) {
        spdlog::error("paired scans: scanner profile {} arrived after sample {}; dropped",
                      profile.sequence, stats_.last_sequence);
        continue;
      }
      const std::uint64_t sequence = profile.sequence;
      if (!InsertPending(std::move(profile))) {
        spdlog::error(
            "paired scans: scanner profile {} is already pending (handed in as a "
            "snapshot?); dropped",
            sequence);
      }
    }
    for (const LatchedPose& pose : poses) IngestPose(pose, read_at);
    const std::uint64_t emitted_before = emitted_;
    EmitReady(poses_read ? std::optional<CellTime>(polled_at) : std::nullopt);
    if (emitted_ == emitted_before) return;
  }
  cv_.notify_all();
}

bool PairedScans::InsertPending(Profile profile) {
  // Nearly always an append: the scanner's profiles come in order, a snapshot comes alone.
  auto it = pending_.end();
  while (it != pending_.begin() && std::prev(it)->sequence > profile.sequence) --it;
  if (it != pending_.begin() && std::prev(it)->sequence == profile.sequence) return false;
  pending_.insert(it, std::move(profile));
  stats_.pending_profiles = pending_.size();
  stats_.max_pending_profiles = std::max(stats_.max_pending_profiles, pending_.size());
  return true;
}

void PairedScans::IngestPose(const LatchedPose& pose, CellTime read_at) {
  stats_.max_pose_delay = std::max(stats_.max_pose_delay, read_at - pose.time);
  // Poses arrive in trigger order: an unpaired profile older than this pose gets none any more.
  while (!unpaired_awaiting_.empty() && unpaired_awaiting_.front() < pose.sequence) {
    unpaired_awaiting_.pop_front();
  }
  if (pose.sequence <= stats_.last_sequence) {
    if (!unpaired_awaiting_.empty() && unpaired_awaiting_.front() == pose.sequence) {
      unpaired_awaiting_.pop_front();
      ++stats_.late_poses_dropped;
    } else {
      ++stats_.poses_without_profile;
    }
    return;
  }
  poses_.insert_or_assign(pose.sequence, pose);
}

void PairedScans::EmitReady(std::optional<CellTime> poses_known_through) {
  while (!pending_.empty()) {
    Profile& head = pending_.front();
    const auto pose = poses_.find(head.sequence);
    if (pose != poses_.end()) {
      LatchedPose latched = std::move(pose->second);
      poses_.erase(pose);
      Emit(std::move(head), std::move(latched));
    } else if (poses_known_through &&
               *poses_known_through >= head.mid_exposure() + settings_.pose_timeout) {
      Emit(std::move(head), std::nullopt);
    } else {
      break;
    }
    pending_.pop_front();
  }
  stats_.pending_profiles = pending_.size();
}

void PairedScans::Emit(Profile profile, std::optional<LatchedPose> pose) {
  const std::uint64_t sequence = profile.sequence;
  DropPosesBefore(sequence);
  if (pose) {
    ++stats_.paired;
    if (in_unpaired_run_) {
      spdlog::info("paired scans: pairing resumed at profile {} ({} unpaired so far)", sequence,
                   stats_.unpaired);
      in_unpaired_run_ = false;
    }
  } else {
    ++stats_.unpaired;
    unpaired_awaiting_.push_back(sequence);
    if (!in_unpaired_run_) {
      spdlog::warn(
          "paired scans: the latched pose of profile {} did not arrive within {:.3f} s of its "
          "exposure; emitting it unpaired (and any that follow, until poses arrive again)",
          sequence, ToSeconds(settings_.pose_timeout));
      in_unpaired_run_ = true;
    }
  }
  stats_.last_sequence = sequence;
  samples_.push_back(
      std::make_shared<const ScanSample>(ScanSample{std::move(profile), std::move(pose)}));
  ++emitted_;
  if (samples_.size() > settings_.capacity) {
    samples_.pop_front();
    ++first_index_;
  }
}

void PairedScans::DropPosesBefore(std::uint64_t sequence) {
  // Their profiles can no longer come (they would have had to come before this one).
  while (!poses_.empty() && poses_.begin()->first < sequence) {
    poses_.erase(poses_.begin());
    ++stats_.poses_without_profile;
  }
}

void PairedScans::AddSnapshot(Profile profile) {
  std::lock_guard lock(mutex_);
  if (profile.sequence <= stats_.last_sequence) {
    throw OutOfOrder(profile.sequence, stats_.last_sequence, "after a later sample was emitted");
  }
  const std::uint64_t sequence = profile.sequence;
  if (!InsertPending(std::move(profile))) {
    throw OutOfOrder(sequence, stats_.last_sequence, "while the same profile is pending");
  }
}

PairedScans::Reader PairedScans::OpenReader() {
  std::lock_guard lock(mutex_);
  return Reader(*this, emitted_);
}

std::vector<ScanSample> PairedScans::Reader::Read(std::size_t max_count,
                                                  std::chrono::steady_clock::time_point deadline) {
  if (max_count == 0) {
    throw Error(ErrorCode::kInvalidArgument, "INVALID_MAX_COUNT", "max_count must be > 0, got 0",
                "max_count");
  }
  std::vector<SamplePtr> batch;
  {
    PairedScans& s = *scans_;
    std::unique_lock lock(s.mutex_);
    s.cv_.wait_until(lock, deadline, [&] { return s.emitted_ > next_; });
    if (behind_ || next_ < s.first_index_) {
      behind_ = true;
      throw Error(ErrorCode::kResourceExhausted, "SCAN_READER_BEHIND",
                  fmt::format("scan reader fell behind: its next sample is #{} but the oldest kept "
                              "is #{}, profile {} (capacity {}, {} emitted); {} samples are lost "
                              "to it",
                              next_, s.first_index_, s.samples_.front()->profile.sequence,
                              s.settings_.capacity, s.emitted_, s.first_index_ - next_));
    }
    const std::uint64_t n = std::min<std::uint64_t>(max_count, s.emitted_ - next_);
    batch.reserve(n);
    const auto first = s.samples_.begin() + static_cast<std::ptrdiff_t>(next_ - s.first_index_);
    batch.assign(first, first + static_cast<std::ptrdiff_t>(n));
    next_ += n;
  }
  // Copy outside the lock: the pump never waits for a reader.
  std::vector<ScanSample> out;
  out.reserve(batch.size());
  for (const SamplePtr& sample : batch) out.push_back(*sample);
  return out;
}

std::uint64_t PairedScans::Reader::backlog() const {
  std::lock_guard lock(scans_->mutex_);
  return scans_->emitted_ - next_;
}

std::optional<ScanSample> PairedScans::WaitForSequence(
    std::uint64_t sequence, std::chrono::steady_clock::time_point deadline) {
  SamplePtr found;
  {
    std::unique_lock lock(mutex_);
    if (!cv_.wait_until(lock, deadline, [&] { return stats_.last_sequence >= sequence; })) {
      return std::nullopt;
    }
    const auto it = std::lower_bound(
        samples_.begin(), samples_.end(), sequence,
        [](const SamplePtr& sample, std::uint64_t seq) { return sample->profile.sequence < seq; });
    if (it == samples_.end() || (*it)->profile.sequence != sequence) {
      throw Error(ErrorCode::kNotFound, "SCAN_SAMPLE_NOT_FOUND",
                  fmt::format("no sample of profile {}: the kept samples run from profile {} to "
                              "{} (capacity {}); it was never received (lost by the scanner, or a "
                              "snapshot not handed in) or already dropped from the buffer",
                              sequence, samples_.front()->profile.sequence,
                              samples_.back()->profile.sequence, settings_.capacity),
                  "sequence");
    }
    found = *it;
  }
  return *found;
}

PairedScansStats PairedScans::stats() const {
  std::lock_guard lock(mutex_);
  return stats_;
}

}  // namespace cellsrv
