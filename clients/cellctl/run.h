#pragma once

// The execution vocabulary of cellctl's `run` commands: the command line's words for the motion
// modes and tool sources, the names of runs and operations, the text forms of runs, their
// tracking-error series and the result of an execution, and the PNG of a run's tracking error
// along the path. The commands themselves are Client methods (client.h), defined in run.cpp.
//
// Units: arc length along the executed path s [mm] (0 at the path's first pose), tracking error
// [mm] (the tool tip's distance from the feature the laser measured there, >= 0), speeds
// [mm/s]; a run's part pose is T_base_part and its tool T_wrist_tool.

#include <optional>
#include <string>

#include "cell/v1/execution_service.pb.h"

namespace cellctl {

/// The command line's words: "blended", "point-to-point"; nullopt for another.
std::optional<cell::v1::MotionMode> MotionModeFromWord(const std::string& word);
/// The word for a mode; "unspecified" for UNSPECIFIED, the number for a value the proto does
/// not define.
std::string MotionModeWord(cell::v1::MotionMode mode);
/// The command line's words: "calibration", "drawing"; nullopt for another.
std::optional<cell::v1::ToolSource> ToolSourceFromWord(const std::string& word);
/// The word for a tool source, as MotionModeWord.
std::string ToolSourceWord(cell::v1::ToolSource tool);
/// "succeeded", "failed", "cancelled"; as MotionModeWord otherwise.
std::string RunStatusWord(cell::v1::RunStatus status);
/// "runs/{id}" from a resource name (returned as is) or a bare id.
std::string RunName(const std::string& name_or_id);
/// "operations/{id}" from a resource name (returned as is) or a bare id.
std::string OperationName(const std::string& name_or_id);

/// A run: name, what was executed (the path, or a given path's label), the localisation and
/// part pose, mode, speed, tool (its source and T_wrist_tool), calibrations, status (and its
/// message), what produced it and when, the path's length, the profiles, the cell time, and the
/// tracking error's summary (samples, covered length, RMS, max, mean, p50, p95).
void PrintRun(const cell::v1::Run& run);
/// One line: name, path (or given label), status, speed, RMS and max, samples, creation time.
void PrintRunLine(const cell::v1::Run& run);
/// The run's series, one row per sample: s [mm], error [mm], speed [mm/s], profile; or a line
/// saying it has none.
void PrintRunSamples(const cell::v1::Run& run);
/// An execution: the stored run (PrintRun) and the profiles taken, located and without pose.
void PrintExecuteResult(const cell::v1::ExecutePathResult& r);

/// Draws the run's tracking error along the path (as the paper's Fig. 8 and 9) to a PNG at
/// `path` (plot.h's size): x the arc length s [mm] from 0 to the path's length, y the error
/// [mm] from 0, the samples as a polyline broken where they have a gap (the look-ahead stretch
/// at the start has none), the title with the run, the path, the RMS and the max, a subtitle
/// with p95, the samples, the covered length, the speed and the status. The run must carry its
/// samples (GetRun with include_samples); without any the plot says so. Returns false with
/// `error` set when the file cannot be written.
bool WriteTrackingErrorPng(const std::string& path, const cell::v1::Run& run, std::string& error);

}  // namespace cellctl
