// cellctl's execution commands (`run execute|show|list|watch`) and the text forms and the plot
// of runs.

#include "run.h"

#include <algorithm>
#include <cstdint>
#include <iostream>
#include <string_view>
#include <utility>
#include <vector>

#include <fmt/format.h>

#include "client.h"
#include "output.h"
#include "plot.h"

namespace cellctl {

namespace v1 = cell::v1;

namespace {

std::string OrDash(const std::string& s) { return s.empty() ? std::string("-") : s; }

// The names, comma-separated; "-" for none.
std::string Joined(const google::protobuf::RepeatedPtrField<std::string>& names) {
  return names.empty() ? std::string("-") : fmt::format("{}", fmt::join(names, ", "));
}

// What a run executed: its stored path, or a given path's label.
std::string ExecutedText(const v1::Run& run) {
  if (!run.path().empty()) return run.path();
  return fmt::format("given path \"{}\"", run.given_path_label());
}

// "runs/x" or "paths/x" from an id; a name (with a '/') as it is.
std::string WithCollection(std::string_view collection, const std::string& name_or_id) {
  return name_or_id.find('/') == std::string::npos ? std::string(collection) + name_or_id
                                                   : name_or_id;
}

// The median spacing of the samples' arc lengths [mm]; 0 with fewer than two.
double MedianSpacing(const v1::Run& run) {
  std::vector<double> steps;
  for (int i = 1; i < run.samples_size(); ++i) {
    steps.push_back(std::abs(run.samples(i).s_mm() - run.samples(i - 1).s_mm()));
  }
  if (steps.empty()) return 0.0;
  const auto middle = steps.begin() + static_cast<std::ptrdiff_t>(steps.size() / 2);
  std::nth_element(steps.begin(), middle, steps.end());
  return *middle;
}

}  // namespace

std::optional<v1::MotionMode> MotionModeFromWord(const std::string& word) {
  if (word == "blended") return v1::MOTION_MODE_BLENDED;
  if (word == "point-to-point") return v1::MOTION_MODE_POINT_TO_POINT;
  return std::nullopt;
}

std::string MotionModeWord(v1::MotionMode mode) {
  switch (mode) {
    case v1::MOTION_MODE_BLENDED:
      return "blended";
    case v1::MOTION_MODE_POINT_TO_POINT:
      return "point-to-point";
    case v1::MOTION_MODE_UNSPECIFIED:
      return "unspecified";
    default:
      return std::to_string(static_cast<int>(mode));
  }
}

std::optional<v1::ToolSource> ToolSourceFromWord(const std::string& word) {
  if (word == "calibration") return v1::TOOL_SOURCE_CALIBRATION;
  if (word == "drawing") return v1::TOOL_SOURCE_DRAWING;
  return std::nullopt;
}

std::string ToolSourceWord(v1::ToolSource tool) {
  switch (tool) {
    case v1::TOOL_SOURCE_CALIBRATION:
      return "calibration";
    case v1::TOOL_SOURCE_DRAWING:
      return "drawing";
    case v1::TOOL_SOURCE_UNSPECIFIED:
      return "unspecified";
    default:
      return std::to_string(static_cast<int>(tool));
  }
}

std::string RunStatusWord(v1::RunStatus status) {
  switch (status) {
    case v1::RUN_STATUS_SUCCEEDED:
      return "succeeded";
    case v1::RUN_STATUS_FAILED:
      return "failed";
    case v1::RUN_STATUS_CANCELLED:
      return "cancelled";
    case v1::RUN_STATUS_UNSPECIFIED:
      return "unspecified";
    default:
      return std::to_string(static_cast<int>(status));
  }
}

std::string RunName(const std::string& name_or_id) { return WithCollection("runs/", name_or_id); }

std::string OperationName(const std::string& name_or_id) {
  return WithCollection("operations/", name_or_id);
}

// --- text forms -------------------------------------------------------------------------------

void PrintRun(const v1::Run& r) {
  const auto& e = r.tracking_error();
  std::cout << "run            " << r.name() << "\n"
            << "executed       " << ExecutedText(r) << "\n"
            << "localisation   " << OrDash(r.localisation()) << "\n"
            << "part pose      " << PoseText(r.part_pose()) << "  (T_base_part)\n"
            << "mode           " << MotionModeWord(r.mode()) << "\n"
            << fmt::format("speed          {:.3f} mm/s\n", r.speed_mm_per_s()) << "tool           "
            << ToolSourceWord(r.tool()) << "  " << PoseText(r.wrist_tool_pose())
            << "  (T_wrist_tool)\n"
            << "calibrations   " << Joined(r.calibrations()) << "\n"
            << "status         " << RunStatusWord(r.status())
            << (r.status_message().empty() ? "" : ": " + r.status_message()) << "\n"
            << "produced by    " << OrDash(r.produced_by()) << "\n"
            << "created        " << TimeText(r.create_time()) << "\n"
            << fmt::format("path length    {:.3f} mm\n", r.path_length_mm());
  if (r.first_profile_sequence() == 0 && r.last_profile_sequence() == 0) {
    std::cout << "profiles       -\n";
  } else {
    std::cout << "profiles       " << r.first_profile_sequence() << ".."
              << r.last_profile_sequence() << "\n";
  }
  std::cout << "cell time      " << SecondsText(r.cell_time()) << "\n"
            << fmt::format("tracking error {} samples, covering {:.3f} of {:.3f} mm\n",
                           e.sample_count(), e.covered_length_mm(), r.path_length_mm())
            << fmt::format("  rms          {:.4f} mm\n", e.rms_mm())
            << fmt::format("  max          {:.4f} mm\n", e.max_mm())
            << fmt::format("  mean         {:.4f} mm\n", e.mean_mm())
            << fmt::format("  p50          {:.4f} mm\n", e.p50_mm())
            << fmt::format("  p95          {:.4f} mm\n", e.p95_mm());
}

void PrintRunLine(const v1::Run& r) {
  const auto& e = r.tracking_error();
  std::cout << fmt::format(
      "{}  {}  {}  {:.1f} mm/s  rms {:.4f} mm  max {:.4f} mm  {} samples  {}\n", r.name(),
      ExecutedText(r), RunStatusWord(r.status()), r.speed_mm_per_s(), e.rms_mm(), e.max_mm(),
      e.sample_count(), TimeText(r.create_time()));
}

void PrintRunSamples(const v1::Run& r) {
  if (r.samples().empty()) {
    std::cout << "samples        (none)\n";
    return;
  }
  std::cout << "samples        " << r.samples_size() << "\n"
            << "         s_mm   error_mm  speed_mm_per_s   profile\n";
  for (const auto& s : r.samples()) {
    std::cout << fmt::format("  {:>11.3f}  {:>9.4f}  {:>14.3f}  {:>8}\n", s.s_mm(), s.error_mm(),
                             s.speed_mm_per_s(), s.profile_sequence());
  }
}

void PrintExecuteResult(const v1::ExecutePathResult& r) {
  PrintRun(r.run());
  std::cout << "profiles taken " << r.profile_count() << ", " << r.located_count()
            << " with the feature located, " << r.unpaired_count() << " without pose\n";
}

bool WriteTrackingErrorPng(const std::string& path, const v1::Run& run, std::string& error) {
  const auto& e = run.tracking_error();
  LinePlot plot;
  plot.title = fmt::format("Tracking error, {} ({}): RMS {:.4f} mm, max {:.4f} mm", run.name(),
                           ExecutedText(run), e.rms_mm(), e.max_mm());
  plot.subtitle = fmt::format(
      "p95 {:.4f} mm, {} samples covering {:.1f} of {:.1f} mm; {} at {:.1f} mm/s, tool from {}; "
      "{}",
      e.p95_mm(), e.sample_count(), e.covered_length_mm(), run.path_length_mm(),
      MotionModeWord(run.mode()), run.speed_mm_per_s(), ToolSourceWord(run.tool()),
      RunStatusWord(run.status()));
  plot.x_label = "arc length s [mm]";
  plot.y_label = "tracking error [mm]";
  plot.points.reserve(static_cast<std::size_t>(run.samples_size()));
  for (const auto& s : run.samples()) plot.points.push_back({s.s_mm(), s.error_mm()});
  // A gap (profiles without the feature, the look-ahead) is left open, not bridged.
  plot.max_gap_x = 10.0 * MedianSpacing(run);
  plot.x_min = 0.0;
  if (run.path_length_mm() > 0.0) plot.x_max = run.path_length_mm();
  plot.y_min = 0.0;
  plot.empty_note = e.sample_count() > 0 ? "the samples were not fetched (GetRun include_samples)"
                                         : "no tracking-error samples in this run";
  return WriteLinePlotPng(path, plot, error);
}

// --- the commands -----------------------------------------------------------------------------

int Client::RunExecute(const v1::ExecutePathRequest& request, bool wait, bool detach) {
  if (!wait) {
    return WithLease([&](const CommandLease& lease) {
      grpc::ClientContext context;
      Deadline(context);
      lease.Attach(context, detach);
      v1::ExecutePathResponse response;
      if (const auto status = execution_->ExecutePath(&context, request, &response); !status.ok()) {
        return Fail(status);
      }
      return Show(response.operation());
    });
  }
  return RunProcedure<v1::ExecutePathResult>(
      *execution_, &v1::ExecutionService::Stub::ExecutePath, request, detach,
      [](const v1::ExecutePathResult& r) {
        PrintExecuteResult(r);
        if (r.run().status() == v1::RUN_STATUS_SUCCEEDED) return kExitOk;
        return Complain(r.run().name() + " did not succeed: it " + RunStatusWord(r.run().status()),
                        kExitServerError);
      });
}

int Client::RunShow(const std::string& name, bool samples, const std::string& plot) {
  v1::GetRunRequest request;
  request.set_name(RunName(name));
  // The plot needs the series even when it is not printed.
  request.set_include_samples(samples || !plot.empty());
  v1::GetRunResponse response;
  {
    grpc::ClientContext context;
    // A long run is many samples.
    Deadline(context, request.include_samples() ? 30.0 : 0.0);
    if (const auto status = execution_->GetRun(&context, request, &response); !status.ok()) {
      return Fail(status);
    }
  }
  const v1::Run& run = response.run();
  if (!plot.empty()) {
    std::string error;
    if (!WriteTrackingErrorPng(plot, run, error)) return Complain(error, kExitServerError);
  }
  if (options_.json) {
    if (!samples) response.mutable_run()->clear_samples();
    PrintJson(response);
    return kExitOk;
  }
  PrintRun(run);
  if (samples) PrintRunSamples(run);
  if (!plot.empty()) {
    std::cout << "wrote " << plot << "  (tracking error along the path, " << run.samples_size()
              << " samples)\n";
  }
  return kExitOk;
}

int Client::RunList(const std::string& path) {
  v1::ListRunsRequest request;
  if (!path.empty()) request.set_path(PathName(path));
  v1::ListRunsResponse all;
  do {
    grpc::ClientContext context;
    Deadline(context);
    v1::ListRunsResponse page;
    if (const auto status = execution_->ListRuns(&context, request, &page); !status.ok()) {
      return Fail(status);
    }
    for (auto& r : *page.mutable_runs()) *all.add_runs() = std::move(r);
    request.set_page_token(page.next_page_token());
  } while (!request.page_token().empty());
  if (options_.json) {
    PrintJson(all);
    return kExitOk;
  }
  if (all.runs().empty()) std::cout << "(no runs)\n";
  for (const auto& r : all.runs()) PrintRunLine(r);
  return kExitOk;
}

int Client::RunWatch(const std::string& operation) {
  // A read: no lease, no deadline (it lasts as long as the execution). Ctrl-C just ends it.
  grpc::ClientContext context;
  v1::StreamTrackingErrorRequest request;
  if (!operation.empty()) request.set_operation(OperationName(operation));
  auto reader = execution_->StreamTrackingError(&context, request);
  v1::StreamTrackingErrorResponse message;
  std::int64_t count = 0;
  double tool_s_mm = 0.0, path_length_mm = 0.0;
  while (reader->Read(&message)) {
    count += message.samples_size();
    tool_s_mm = message.tool_s_mm();
    path_length_mm = message.path_length_mm();
    if (options_.json) {
      std::cout << JsonLine(message) << "\n" << std::flush;
      continue;
    }
    std::cout << fmt::format("tool at {:.3f} of {:.3f} mm: {} sample(s)\n", tool_s_mm,
                             path_length_mm, message.samples_size());
    for (const auto& s : message.samples()) {
      std::cout << fmt::format("  s {:>10.3f} mm  error {:.4f} mm\n", s.s_mm(), s.error_mm());
    }
    std::cout << std::flush;
  }
  const auto status = reader->Finish();
  if (!status.ok()) return Fail(status);
  if (!options_.json) {
    std::cout << fmt::format("ended          {} samples, the tool at {:.3f} of {:.3f} mm\n", count,
                             tool_s_mm, path_length_mm);
  }
  return kExitOk;
}

}  // namespace cellctl
