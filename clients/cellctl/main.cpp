// cellctl: command-line client of the cell server.
//
//   cellctl [--address host:port] [--json] [--timeout-s N] [--client-name NAME]
//           [--lease-id ID] <command>
//   commands: info | state | health | backup [--id ID] |
//             lease hold [--seconds N] | lease status |
//             ops list [--filter F] [--page-size N] | ops get NAME | ops wait NAME [--for-s N] |
//             ops watch NAME | ops cancel NAME |
//             robot state | robot stream [--count N] [--decimation D] |
//             robot move (--joints-deg J1,..,J6 | --pose X,Y,Z,QW,QX,QY,QZ) [--linear]
//                        [--speed-mm-per-s V] [--speed-fraction F] [--detach [--no-wait]] |
//             robot jog --frame base|tool|joint --axis x|y|z|rx|ry|rz|j1..j6 --speed V
//                       [--hold-ms N] [--duration-s S] |
//             robot stop | robot reset | robot tool --pose X,Y,Z,QW,QX,QY,QZ |
//             sim truth | sim fault KIND [--latency-ms N --window-ms N] [--reason R] |
//             sim clock [--factor F | --pause | --free-running] | sim step --cycles N |
//             sim sensors | sim place-part [--seed N | --pose X,Y,Z,QW,QX,QY,QZ] |
//             sim scanner-fault disconnect|reconnect|dropout|noise [--duration-ms N]
//                               [--sigma-mm S] |
//             scanner profile [--json] | scanner start --rate-hz N | scanner stop |
//             scanner trigger [--wait-for-pose] |
//             scanner record --out FILE [--count N] [--format csv|jsonl] |
//             scanner scan --to X,Y,Z,QW,QX,QY,QZ [--speed-mm-per-s V] [--rate-hz N]
//                          [--out FILE [--format csv|jsonl]] [--detach] |
//             camera snapshot --id ID --out FILE.png |
//             calibrate laser [--id ID] [--name NAME] [--ball-center-mm X,Y,Z]
//                             [--ball-diameter-mm D] [--field-positions N] [--orientations N]
//                             [--max-tilt-deg D] [--sweep-speed-mm-per-s V]
//                             [--scanner-rate-hz R] [--keep-current] [--detach] |
//             calibrate tool [--id ID] [--name NAME] [--station-mm X,Y,Z] [--small-rotations N]
//                            [--small-rotation-deg D] [--large-rotations N]
//                            [--large-rotation-deg D] [--servo-tolerance-px P] [--keep-current]
//                            [--detach] |
//             calibrate overhead [--id ID] [--name NAME] [--keep-current] [--detach] |
//             calibrate verify [NAME | --kind laser|tool] [--tolerance-mm T] [--detach] |
//             calibration list [--kind laser|tool|overhead] | calibration show NAME |
//             calibration activate NAME | calibration delete NAME |
//             model create --type fillet|corner|step|groove|lap --region Y_MIN Y_MAX [--id ID]
//                          [--name NAME] | model get NAME | model list | model delete NAME |
//             teach locate --model NAME [--png FILE] [--search Y_MIN Y_MAX] |
//             teach coarse --model NAME [--direction +x|-x] [--spacing MM] [--max-length MM]
//                          [--ambiguity nearest|ask]
//                          [--step-speed-fraction F] [--start-pose X,Y,Z,QW,QX,QY,QZ] [--id ID]
//                          [--name NAME] [--detach] |
//             teach fine --coarse PATH [--mode continuous|stop-and-look] [--speed MM_PER_S]
//                        [--rate-hz R] [--spacing MM] [--smoothing MM] [--look-spacing MM]
//                        [--direction +x|-x] [--id ID] [--name NAME] [--detach] |
//             session create --model NAME [--id ID] | session get NAME | session delete NAME |
//             session locate NAME [--png FILE] | session choose NAME INDEX |
//             session align NAME [--half-length MM] [--keep-position] |
//             session record NAME [--orientation feature|tool] [--rotation RX RY RZ] |
//             session finish NAME [--path-id ID] [--name DISPLAY] |
//             path get NAME | path list [--kind coarse|fine] | path delete NAME |
//             path export NAME --format csv|json|ply --out FILE |
//             part teach-reference --path PATH [--path PATH]... [--id ID] [--name NAME]
//                                  [--pose X,Y,Z,QW,QX,QY,QZ] [--sweep-speed-mm-per-s V]
//                                  [--detach] |
//             part localise REFERENCE [--id ID] [--coarse-pose X,Y,Z,QW,QX,QY,QZ]
//                           [--max-rms-mm R] [--min-inlier-fraction F] [--max-rounds N]
//                           [--detach] |
//             part show NAME | part list [--localisations [--reference REF]] |
//             part delete NAME | part transfer PATH --localisation LOC [--out FILE.csv] |
//             part background [--id ID] [--detach] |
//             run execute PATH [--localisation LOC] [--speed MM_PER_S]
//                         [--mode blended|point-to-point] [--tool calibration|drawing]
//                         [--blend MM] [--approach MM] [--rate HZ] [--edge-model ID] [--id RUN_ID]
//                         [--detach] [--no-wait] |
//             run show RUN [--samples] [--plot FILE.png] | run list [--path PATH] |
//             run watch [OPERATION]
//
// Commands that move the robot or change a device (robot move, jog, reset, tool; scanner start,
// stop, trigger, scan; calibrate; calibration activate of a tool calibration; teach coarse and
// fine; session locate and align; part teach-reference, localise and background; run execute)
// take the cell's control lease for as long as they run, named by --client-name (default
// cellctl@<hostname>), or use the lease given with --lease-id (e.g. one that `cellctl lease hold`
// keeps). robot stop never needs it.
//
// Commands that wait for an operation (robot move, scanner scan, calibrate, teach coarse and
// fine, session align, part teach-reference, localise and background, run execute) show its
// progress: one line redrawn in place on a terminal, a line per stage and per 10 % otherwise.
// Ctrl-C asks the server to cancel the operation and waits for it to end (a second Ctrl-C quits
// at once). calibrate ends with the calibration's quality report (with --json: the result message);
// calibrate verify exits 1 when the calibration no longer holds. Calibration NAMEs are
// "calibrations/{id}" or just the id, edge model NAMEs "edgeModels/{id}" or the id, path NAMEs
// "paths/{id}" or the id, session NAMEs "teachingSessions/{id}" or the id. model create and teach
// locate use the scanner's latest profile (teach locate draws it in the terminal and, with --png,
// to a PNG file); a feature not found is a result (exit 0), in session locate too (which takes a
// profile of its own and, with --png, draws it). path export writes the path's poses (formats in
// teach.h).
//
// Localisation: part teach-reference sweeps the key areas of a reference part (the defaults
// along the first --path, which gives the part frame too unless --pose does; every path given is
// linked to it) and prints the part, each area's scan and the conditioning; part localise sweeps
// them again from --coarse-pose (T_base_part; without it the overhead camera gives it) and prints
// the part pose found (mm, and roll, pitch, yaw in degrees), the residual, the inlier fraction,
// the iterations, every round and each key area's fit; a match that fails the quality gate ends
// the operation with its error (exit 1, reason LOCALISATION_POOR_MATCH, the figures in the
// message) and nothing is stored. part background takes the overhead camera's image of the
// empty table. Reference part NAMEs and REFERENCEs are "referenceParts/{id}" or the id (part
// show also takes a "localisations/{id}"), LOCs "localisations/{id}" or the id; part delete
// refuses a reference part a path or a localisation refers to. part transfer prints the path
// moved onto the localised part or, with --out, writes its poses as path export --format csv
// does.
//
// Execution: run execute moves the tool along a taught path (PATH: "paths/{id}" or the id),
// moved onto a localised part by --localisation (LOC: "localisations/{id}" or the id), while the
// laser measures the tracking error; its progress is the arc length the tool reached, and it ends
// with the run's summary (RMS, max, p50, p95 of the tracking error, the samples and the length
// they cover), exit 1 when the run did not succeed. --no-wait prints the operation at once; it
// needs --detach (or a --lease-id held elsewhere), since the end of cellctl's own lease would
// cancel the execution. run show prints a run (RUN: "runs/{id}" or the id), with --samples its
// tracking-error series, with --plot its tracking error along the path drawn to a PNG; run list
// lists the runs (of --path); run watch prints the running execution's tracking error (of
// OPERATION, "operations/{id}" or the id) batch by batch until it ends (NOT_FOUND when none
// runs).
//
// Exit status: 0 on success, 1 when the server answered with an error (printed to stderr as
// "cellctl: CODE: message (reason R, field F)"), 2 on bad usage, 3 when the server cannot be
// reached.

#include <cstdint>
#include <iostream>
#include <map>
#include <random>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

#include "calibrate.h"
#include "client.h"
#include "output.h"
#include "part.h"
#include "run.h"
#include "teach.h"

namespace {

using cellctl::Complain;
using cellctl::kExitUsage;
namespace v1 = cell::v1;

int Usage(const std::string& message) { return Complain(message, kExitUsage); }

// Parses a pose option's "X,Y,Z,QW,QX,QY,QZ"; false after printing the usage error.
bool ParsePose(const std::string& option, const std::string& text, v1::Pose* pose) {
  std::vector<double> v;
  if (!cellctl::ParseNumbers(text, 7, v)) {
    Usage(option + " needs 7 numbers: X,Y,Z (mm),QW,QX,QY,QZ");
    return false;
  }
  cellctl::SetPose(v, pose);
  return true;
}

// Parses a position option's "X,Y,Z" [mm]; false after printing the usage error.
bool ParseVector(const std::string& option, const std::string& text, v1::Vector3Mm* v) {
  std::vector<double> xyz;
  if (!cellctl::ParseNumbers(text, 3, xyz)) {
    Usage(option + " needs 3 numbers: X,Y,Z (mm)");
    return false;
  }
  v->set_x_mm(xyz[0]);
  v->set_y_mm(xyz[1]);
  v->set_z_mm(xyz[2]);
  return true;
}

const std::map<std::string, cellctl::ScanFormat> kScanFormats = {
    {"csv", cellctl::ScanFormat::kCsv}, {"jsonl", cellctl::ScanFormat::kJsonl}};

}  // namespace

static int Run(int argc, char** argv) {
  cellctl::Options options;
  options.client_name = cellctl::DefaultClientName();
  CLI::App cli{"cellctl: command-line client of the robot cell server"};
  cli.require_subcommand(1);
  cli.add_option("-a,--address", options.address, "server address host:port")
      ->envname("CELLCTL_ADDRESS")
      ->capture_default_str();
  cli.add_flag("--json", options.json, "machine-readable JSON output");
  cli.add_option("--timeout-s", options.timeout_s, "deadline of each call in seconds")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  cli.add_option("--client-name", options.client_name,
                 "who holds the control lease for this command")
      ->capture_default_str();
  cli.add_option("--lease-id", options.lease_id,
                 "use this control lease (held elsewhere, e.g. by `cellctl lease hold`) instead "
                 "of taking one")
      ->envname("CELLCTL_LEASE_ID");

  auto* info = cli.add_subcommand("info", "server version, cell kind, drivers");
  auto* state = cli.add_subcommand("state", "cell mode, operations, device holds, the lease");
  auto* health = cli.add_subcommand("health", "grpc.health.v1 status (exit 0 when SERVING)");
  auto* backup = cli.add_subcommand("backup", "start an online backup of the cell database");
  std::string backup_id;
  backup->add_option("--id", backup_id, "backup id ([a-z][a-z0-9-]*); default from the time");

  auto* lease = cli.add_subcommand("lease", "the cell's control lease");
  lease->require_subcommand(1);
  auto* lease_hold =
      lease->add_subcommand("hold", "take the lease and keep it until killed or N s pass");
  double hold_s = 0.0;
  lease_hold->add_option("--seconds", hold_s, "release after N s (default: until interrupted)")
      ->check(CLI::NonNegativeNumber);
  auto* lease_status = lease->add_subcommand("status", "who holds the lease, how the last ended");

  auto* ops = cli.add_subcommand("ops", "long-running operations");
  ops->require_subcommand(1);
  std::string name, filter;
  int page_size = 0;
  double for_s = 60.0;
  auto* list = ops->add_subcommand("list", "list operations, newest first");
  list->add_option("--filter", filter, "e.g. 'done = false' or 'kind = \"backup_database\"'");
  list->add_option("--page-size", page_size, "operations per request")->check(CLI::Range(0, 1000));
  auto* get = ops->add_subcommand("get", "show one operation");
  auto* wait = ops->add_subcommand("wait", "wait until an operation is done");
  wait->add_option("--for-s", for_s, "wait at most this long")->check(CLI::Range(0.0, 600.0));
  auto* watch = ops->add_subcommand("watch", "stream an operation's progress until done");
  auto* cancel = ops->add_subcommand("cancel", "ask an operation to stop");
  for (auto* sub : {get, wait, watch, cancel}) {
    sub->add_option("name", name, "operations/{operation}")->required();
  }

  auto* robot = cli.add_subcommand("robot", "the robot: state, motion, jog, stop, tool");
  robot->require_subcommand(1);
  auto* robot_state = robot->add_subcommand("state", "the latest controller cycle");
  auto* robot_stream = robot->add_subcommand("stream", "stream states as JSON lines");
  std::int64_t count = 0;
  int decimation = 1;
  robot_stream->add_option("--count", count, "stop after N messages (0: until interrupted)");
  robot_stream->add_option("--decimation", decimation, "every n-th cycle")
      ->check(CLI::Range(1, 250));
  auto* robot_move = robot->add_subcommand(
      "move", "move to joints or a tool pose, holding the lease until it is done");
  std::string joints_deg, pose_text;
  bool linear = false, no_wait = false, detach = false;
  double speed_mm_per_s = 0.0, speed_fraction = 0.0;
  auto* joints_opt = robot_move->add_option("--joints-deg", joints_deg, "J1,..,J6 in degrees");
  auto* pose_opt =
      robot_move->add_option("--pose", pose_text, "X,Y,Z (mm),QW,QX,QY,QZ: T_base_tool");
  joints_opt->excludes(pose_opt);
  robot_move->add_flag("--linear", linear, "straight line of the tool (needs --pose)");
  robot_move->add_option("--speed-mm-per-s", speed_mm_per_s, "linear speed (default 50)");
  robot_move->add_option("--speed-fraction", speed_fraction, "joint speed fraction (default 0.25)");
  robot_move->add_flag("--detach", detach,
                       "start the move detached from the lease (if the server allows it)");
  robot_move->add_flag("--no-wait", no_wait, "return the operation at once (needs --detach)");
  auto* robot_jog = robot->add_subcommand("jog", "hold-to-run jog along one axis");
  std::string frame = "base", axis;
  double speed = 0.0, jog_duration_s = 0.0;
  int hold_ms = 0;
  robot_jog->add_option("--frame", frame, "base, tool or joint")
      ->check(CLI::IsMember({"base", "tool", "joint"}));
  robot_jog->add_option("--axis", axis, "x, y, z (mm/s), rx, ry, rz (deg/s) or j1..j6 (deg/s)")
      ->required()
      ->check(CLI::IsMember({"x", "y", "z", "rx", "ry", "rz", "j1", "j2", "j3", "j4", "j5", "j6"}));
  robot_jog->add_option("--speed", speed, "signed speed along the axis")->required();
  robot_jog->add_option("--hold-ms", hold_ms, "how long each jog holds, cell time (default 200)")
      ->check(CLI::Range(1, 1000));
  robot_jog
      ->add_option("--duration-s", jog_duration_s,
                   "keep jogging this long, refreshed every ~100 ms (default: one jog)")
      ->check(CLI::NonNegativeNumber);
  auto* robot_stop = robot->add_subcommand("stop", "controlled stop; cancels the motion");
  auto* robot_reset = robot->add_subcommand("reset", "reset a protective stop");
  auto* robot_tool = robot->add_subcommand("tool", "select the tool transform T_wrist_tool");
  std::string tool_text;
  robot_tool->add_option("--pose", tool_text, "X,Y,Z (mm),QW,QX,QY,QZ")->required();

  auto* simc = cli.add_subcommand("sim", "the mock cell's simulation API");
  simc->require_subcommand(1);
  auto* sim_truth = simc->add_subcommand("truth", "true flange and tool pose vs the report");
  auto* sim_fault = simc->add_subcommand("fault", "inject a fault");
  std::string fault, fault_reason;
  int latency_ms = 0, window_ms = 0;
  sim_fault
      ->add_option("kind", fault,
                   "protective-stop, estop-press, estop-release, link-loss, link-restore, "
                   "latency-spike")
      ->required()
      ->check(CLI::IsMember({"protective-stop", "estop-press", "estop-release", "link-loss",
                             "link-restore", "latency-spike"}));
  sim_fault->add_option("--latency-ms", latency_ms, "latency-spike: latency");
  sim_fault->add_option("--window-ms", window_ms, "latency-spike: how long");
  sim_fault->add_option("--reason", fault_reason, "protective-stop: the safety system's reason");
  auto* sim_clock = simc->add_subcommand("clock", "show or set the simulated clock");
  double factor = -1.0;
  bool pause = false, free_running = false;
  auto* factor_opt = sim_clock->add_option("--factor", factor, "simulated s per wall s");
  auto* pause_opt = sim_clock->add_flag("--pause", pause, "pause (then use sim step)");
  auto* free_opt = sim_clock->add_flag("--free-running", free_running, "as fast as possible");
  factor_opt->excludes(pause_opt)->excludes(free_opt);
  pause_opt->excludes(free_opt);
  auto* sim_step = simc->add_subcommand("step", "advance a paused clock");
  std::int64_t cycles = 0;
  sim_step->add_option("--cycles", cycles, "4 ms controller cycles")->required();
  auto* sim_sensors =
      simc->add_subcommand("sensors", "true laser and tool mountings, cameras, part, ball");
  auto* sim_place = simc->add_subcommand("place-part", "put the part at a seeded random pose");
  std::uint64_t place_seed = 0;
  std::string place_pose;
  auto* seed_opt = sim_place->add_option("--seed", place_seed, "seed of the random pose");
  auto* place_pose_opt =
      sim_place->add_option("--pose", place_pose, "X,Y,Z (mm),QW,QX,QY,QZ: T_world_part");
  seed_opt->excludes(place_pose_opt);
  auto* sim_scanner_fault = simc->add_subcommand("scanner-fault", "inject a scanner fault");
  std::string scanner_fault;
  int fault_duration_ms = 0;
  double fault_sigma_mm = 0.0;
  sim_scanner_fault->add_option("kind", scanner_fault, "disconnect, reconnect, dropout, noise")
      ->required()
      ->check(CLI::IsMember({"disconnect", "reconnect", "dropout", "noise"}));
  sim_scanner_fault->add_option("--duration-ms", fault_duration_ms, "dropout: how long");
  sim_scanner_fault->add_option("--sigma-mm", fault_sigma_mm,
                                "noise: range noise (1 sigma); negative restores");

  auto* scanner = cli.add_subcommand("scanner", "the laser profile scanner");
  scanner->require_subcommand(1);
  auto* scanner_profile = scanner->add_subcommand("profile", "the latest profile");
  bool profile_json = false;
  scanner_profile->add_flag("--json", profile_json, "the whole profile as JSON");
  auto* scanner_start = scanner->add_subcommand("start", "free-running at a rate");
  double rate_hz = 0.0;
  scanner_start->add_option("--rate-hz", rate_hz, "profiles per second")->required();
  auto* scanner_stop = scanner->add_subcommand("stop", "stop free-running");
  auto* scanner_trigger = scanner->add_subcommand("trigger", "one stop-and-look profile");
  bool wait_for_pose = false;
  scanner_trigger->add_flag("--wait-for-pose", wait_for_pose,
                            "also wait for the pose latched at the exposure");
  auto* scanner_record = scanner->add_subcommand(
      "record", "write every profile and its latched pose (StreamScan) to a file");
  std::string record_out, record_format = "csv";
  std::int64_t record_count = 0;
  scanner_record->add_option("--out", record_out, "file to write")->required();
  scanner_record
      ->add_option("--count", record_count, "stop after N profiles (0: until interrupted)")
      ->check(CLI::NonNegativeNumber);
  scanner_record->add_option("--format", record_format, "csv (default) or jsonl")
      ->check(CLI::IsMember({"csv", "jsonl"}));
  auto* scanner_scan = scanner->add_subcommand(
      "scan", "a linear scan operation: scanner on, straight line to --to, scanner off (waits)");
  std::string scan_to, scan_out, scan_format = "csv";
  double scan_speed_mm_per_s = 0.0, scan_rate_hz = 0.0;
  bool scan_detach = false;
  scanner_scan->add_option("--to", scan_to, "X,Y,Z (mm),QW,QX,QY,QZ: T_base_tool at the end")
      ->required();
  scanner_scan->add_option("--speed-mm-per-s", scan_speed_mm_per_s, "tool speed (default 20)");
  scanner_scan->add_option("--rate-hz", scan_rate_hz, "profile rate (default 200)");
  auto* scan_out_opt =
      scanner_scan->add_option("--out", scan_out, "also record the scan's profiles to a file");
  scanner_scan->add_option("--format", scan_format, "csv (default) or jsonl, with --out")
      ->check(CLI::IsMember({"csv", "jsonl"}))
      ->needs(scan_out_opt);
  scanner_scan->add_flag("--detach", scan_detach,
                         "start the scan detached from the lease (if the server allows it)");

  auto* camera = cli.add_subcommand("camera", "the cameras");
  camera->require_subcommand(1);
  auto* camera_snapshot = camera->add_subcommand("snapshot", "grab one frame as PNG");
  std::string camera_id, camera_out;
  camera_snapshot->add_option("--id", camera_id, "camera id (see info)")->required();
  camera_snapshot->add_option("--out", camera_out, "PNG file to write")->required();

  // Calibration. The server checks the ranges (INVALID_ARGUMENT naming the field); 0 and unset
  // mean its defaults.
  auto* calibrate =
      cli.add_subcommand("calibrate", "run a calibration procedure (holds the lease; waits)");
  calibrate->require_subcommand(1);
  std::string cal_id, cal_name;
  bool keep_current = false, cal_detach = false;
  const auto common = [&](CLI::App* sub) {
    sub->add_option("--id", cal_id, "calibration id ([a-z][a-z0-9-]*); default from the time");
    sub->add_option("--name", cal_name, "a name for people (default: the id)");
    sub->add_flag("--keep-current", keep_current,
                  "store the new version without making it active (the first of its kind is)");
    sub->add_flag("--detach", cal_detach,
                  "start it detached from the lease (if the server allows it)");
  };
  auto* cal_laser =
      calibrate->add_subcommand("laser", "T_wrist_laser by ball matching (sweeps over the ball)");
  common(cal_laser);
  std::string ball_center;
  double ball_diameter_mm = 0.0, max_tilt_deg = 0.0, sweep_speed = 0.0, scanner_rate_hz = 0.0;
  int field_positions = 0, orientations = 0;
  auto* ball_center_opt = cal_laser->add_option("--ball-center-mm", ball_center,
                                                "X,Y,Z: the ball's centre, roughly (within 10 mm)");
  cal_laser->add_option("--ball-diameter-mm", ball_diameter_mm, "default: the configuration's");
  cal_laser->add_option("--field-positions", field_positions,
                        "ball places in the field of view, 3 to 9 (default 5)");
  cal_laser->add_option("--orientations", orientations,
                        "flange orientations about the ball, 3 to 16 (default 9)");
  cal_laser->add_option("--max-tilt-deg", max_tilt_deg, "their largest tilt, 1 to 45 (default 15)");
  cal_laser->add_option("--sweep-speed-mm-per-s", sweep_speed, "1 to 50 (default 10)");
  cal_laser->add_option("--scanner-rate-hz", scanner_rate_hz, "during the sweeps (default 500)");
  auto* cal_tool =
      calibrate->add_subcommand("tool", "T_wrist_tool with the two tool cameras (visual servoing)");
  common(cal_tool);
  std::string station;
  int small_rotations = 0, large_rotations = 0;
  double small_rotation_deg = 0.0, large_rotation_deg = 0.0, servo_tolerance_px = 0.0;
  auto* station_opt = cal_tool->add_option(
      "--station-mm", station, "X,Y,Z: where both tool cameras see the tip (default: config)");
  cal_tool->add_option("--small-rotations", small_rotations, "3 to 12 (default 4)");
  cal_tool->add_option("--small-rotation-deg", small_rotation_deg, "1 to 10 (default 5)");
  cal_tool->add_option("--large-rotations", large_rotations, "3 to 24 (default 8)");
  cal_tool->add_option("--large-rotation-deg", large_rotation_deg, "10 to 45 (default 30)");
  cal_tool->add_option("--servo-tolerance-px", servo_tolerance_px, "0.02 to 2 (default 0.1)");
  auto* cal_overhead =
      calibrate->add_subcommand("overhead", "the overhead camera's mapping to the table");
  common(cal_overhead);
  auto* cal_verify = calibrate->add_subcommand(
      "verify", "re-check a calibration (exit 1 when it no longer holds)");
  std::string verify_name, verify_kind;
  double tolerance_mm = 0.0;
  cal_verify->add_flag("--detach", cal_detach,
                       "start it detached from the lease (if the server allows it)");
  auto* verify_name_opt =
      cal_verify->add_option("name", verify_name, "calibrations/{id} or the id");
  cal_verify->add_option("--kind", verify_kind, "the active calibration of this kind")
      ->check(CLI::IsMember({"laser", "tool"}))
      ->excludes(verify_name_opt);
  cal_verify->add_option("--tolerance-mm", tolerance_mm, "largest drift (default 0.1)");

  auto* calibration = cli.add_subcommand("calibration", "stored calibration versions");
  calibration->require_subcommand(1);
  std::string list_kind, calibration_name;
  auto* cal_list = calibration->add_subcommand("list", "calibrations, oldest first");
  cal_list->add_option("--kind", list_kind, "only this kind")
      ->check(CLI::IsMember({"laser", "tool", "overhead"}));
  auto* cal_show = calibration->add_subcommand("show", "one calibration's quality report");
  auto* cal_activate = calibration->add_subcommand(
      "activate", "make it the active one of its kind (a tool one: holds the lease)");
  auto* cal_delete =
      calibration->add_subcommand("delete", "delete one that is not active and unused");
  for (auto* sub : {cal_show, cal_activate, cal_delete}) {
    sub->add_option("name", calibration_name, "calibrations/{id} or the id")->required();
  }

  // Teaching. As for calibration, the server checks the values (INVALID_ARGUMENT naming the
  // field); 0 and unset mean its defaults.
  auto* model = cli.add_subcommand("model", "edge models: learn, show, list, delete");
  model->require_subcommand(1);
  auto* model_create = model->add_subcommand(
      "create", "learn an edge model from the scanner's latest profile and a region of it");
  std::string model_type, model_id, model_display_name, model_name;
  std::vector<double> region;
  model_create->add_option("--type", model_type, "fillet, corner, step, groove or lap")
      ->required()
      ->check(CLI::IsMember({"fillet", "corner", "step", "groove", "lap"}));
  model_create
      ->add_option("--region", region,
                   "Y_MIN Y_MAX: the y range of the profile with the feature and some of its "
                   "faces [mm]")
      ->required()
      ->expected(2);
  model_create->add_option("--id", model_id,
                           "edge model id ([a-z][a-z0-9-]*); default from the time");
  model_create->add_option("--name", model_display_name, "a name for people (default: the id)");
  auto* model_get = model->add_subcommand("get", "one edge model with its figures");
  auto* model_list = model->add_subcommand("list", "edge models, oldest first");
  auto* model_delete = model->add_subcommand("delete", "delete one no path was taught with");
  for (auto* sub : {model_get, model_delete}) {
    sub->add_option("name", model_name, "edgeModels/{id} or the id")->required();
  }

  auto* teach = cli.add_subcommand(
      "teach", "locate the feature; teach coarse and fine paths (these hold the lease; wait)");
  teach->require_subcommand(1);
  auto* teach_locate = teach->add_subcommand(
      "locate", "locate an edge model in the scanner's latest profile and draw it");
  std::string locate_model, locate_png;
  std::vector<double> search;
  teach_locate->add_option("--model", locate_model, "edgeModels/{id} or the id")->required();
  teach_locate->add_option("--png", locate_png, "also draw the profile and the result to a PNG");
  teach_locate->add_option("--search", search, "Y_MIN Y_MAX: search only this window [mm]")
      ->expected(2);
  std::string teach_id, teach_display_name;
  bool teach_detach = false;
  const auto teach_common = [&](CLI::App* sub) {
    sub->add_option("--id", teach_id, "path id ([a-z][a-z0-9-]*); default from the time");
    sub->add_option("--name", teach_display_name, "a name for people (default: the id)");
    sub->add_flag("--detach", teach_detach,
                  "start it detached from the lease (if the server allows it)");
  };
  auto* teach_coarse = teach->add_subcommand(
      "coarse", "teach a coarse path stop and look from where the laser looks");
  teach_common(teach_coarse);
  std::string coarse_model, direction, start_pose;
  double coarse_spacing_mm = 0.0, max_length_mm = 0.0, step_speed_fraction = 0.0;
  teach_coarse->add_option("--model", coarse_model, "edgeModels/{id} or the id")->required();
  teach_coarse->add_option("--direction", direction, "+x (default) or -x: along the laser's x")
      ->check(CLI::IsMember({"+x", "-x"}));
  teach_coarse->add_option("--spacing", coarse_spacing_mm,
                           "between the points [mm], 1 to 50 "
                           "(default 10)");
  teach_coarse->add_option("--max-length", max_length_mm,
                           "stop after this length [mm] "
                           "(default 2000)");
  std::string ambiguity;
  teach_coarse
      ->add_option("--ambiguity", ambiguity,
                   "where several candidates fit: nearest (default: the one nearest the "
                   "prediction) or ask (wait for `session choose` on the session named after the "
                   "operation)")
      ->check(CLI::IsMember({"nearest", "ask"}));
  teach_coarse->add_option("--step-speed-fraction", step_speed_fraction,
                           "speed of the steps, (0, 1] of each joint's maximum (default 0.25)");
  auto* start_pose_opt =
      teach_coarse->add_option("--start-pose", start_pose,
                               "X,Y,Z (mm),QW,QX,QY,QZ: T_base_tool of the first look "
                               "(default: where the robot is)");
  auto* teach_fine = teach->add_subcommand(
      "fine", "teach a fine path along a coarse one (continuous motion, paired scans)");
  teach_common(teach_fine);
  std::string coarse_path, fine_mode;
  double fine_speed = 0.0, fine_rate_hz = 0.0, fine_spacing_mm = 0.0, smoothing_mm = 0.0,
         look_spacing_mm = 0.0;
  teach_fine->add_option("--coarse", coarse_path, "the coarse path: paths/{id} or the id")
      ->required();
  teach_fine->add_option("--mode", fine_mode, "continuous (default) or stop-and-look")
      ->check(CLI::IsMember({"continuous", "stop-and-look"}));
  teach_fine->add_option("--speed", fine_speed,
                         "continuous: along the path [mm/s], (0, 100] "
                         "(default 10)");
  teach_fine->add_option("--rate-hz", fine_rate_hz, "continuous: scanner rate (default 500)");
  teach_fine->add_option("--spacing", fine_spacing_mm, "between the fine poses [mm] (default 0.5)");
  teach_fine->add_option("--smoothing", smoothing_mm, "half-width of the smoothing [mm]");
  teach_fine->add_option("--look-spacing", look_spacing_mm,
                         "stop-and-look: between the looks [mm] (default 0.5)");
  std::string fine_direction;
  teach_fine
      ->add_option("--direction", fine_direction,
                   "+x (default) or -x: the laser's x along the path or against it; give the "
                   "direction the coarse path was taught with")
      ->check(CLI::IsMember({"+x", "-x"}));

  // Manual teaching: the operator jogs the robot (robot jog, or a lease of their own with
  // --lease-id) and a session looks, aligns and records.
  auto* session = cli.add_subcommand(
      "session", "manual teaching: locate, align and record points by hand, store a coarse path");
  session->require_subcommand(1);
  std::string session_name, session_model, session_id;
  auto* session_create =
      session->add_subcommand("create", "start a session (needs an active laser calibration)");
  session_create->add_option("--model", session_model, "edgeModels/{id} or the id")->required();
  session_create->add_option("--id", session_id,
                             "session id ([a-z][a-z0-9-]*); default from the time");
  auto* session_get = session->add_subcommand("get", "a session: its points and its last look");
  auto* session_delete = session->add_subcommand("delete", "abandon a session; nothing is stored");
  auto* session_locate = session->add_subcommand(
      "locate",
      "take a profile where the robot is and locate the feature (holds the lease): the look's "
      "status and candidates");
  std::string session_png;
  session_locate->add_option(
      "--png", session_png,
      "also draw the look's profile and candidates to a PNG (the look does not carry its "
      "profile: the scanner's latest is read right after, under the same lease)");
  auto* session_choose =
      session->add_subcommand("choose", "choose a candidate of an ambiguous look");
  int candidate_index = 0;
  auto* session_align = session->add_subcommand(
      "align",
      "square the laser plane to the path with a short pass, and put the feature at the "
      "model's place (an operation; holds the lease; waits)");
  double half_length_mm = 0.0;
  bool keep_position = false;
  session_align->add_option("--half-length", half_length_mm,
                            "half-length of the pass along the laser's x [mm], 1 to 20 "
                            "(default 4)");
  session_align->add_flag("--keep-position", keep_position,
                          "only turn the laser: keep the feature where it is in the laser plane");
  auto* session_record = session->add_subcommand("record", "record the last look's feature point");
  std::string record_orientation;
  std::vector<double> record_rotation;
  session_record
      ->add_option("--orientation", record_orientation,
                   "feature (default: x along the path, z into the surface) or tool (as "
                   "jogged)")
      ->check(CLI::IsMember({"feature", "tool"}));
  session_record
      ->add_option("--rotation", record_rotation,
                   "RX RY RZ: a rotation relative to that orientation, about its x, then y, then "
                   "z [deg], each within +-180")
      ->expected(3);
  auto* session_finish =
      session->add_subcommand("finish", "store the recorded points as a coarse path; ends it");
  std::string finish_path_id, finish_display_name;
  session_finish->add_option("--path-id", finish_path_id,
                             "path id ([a-z][a-z0-9-]*); default from the time");
  session_finish->add_option("--name", finish_display_name, "a name for people (default: the id)");
  for (auto* sub : {session_get, session_delete, session_locate, session_choose, session_align,
                    session_record, session_finish}) {
    sub->add_option("name", session_name, "teachingSessions/{id} or the id")->required();
  }
  session_choose->add_option("index", candidate_index, "the candidate's index, as `locate` shows")
      ->required();

  auto* path = cli.add_subcommand("path", "taught paths: show, list, delete, export");
  path->require_subcommand(1);
  std::string path_name, path_kind, export_format, export_out;
  auto* path_get = path->add_subcommand("get", "one path: figures, first and last pose");
  auto* path_list = path->add_subcommand("list", "paths, oldest first");
  path_list->add_option("--kind", path_kind, "only this kind")
      ->check(CLI::IsMember({"coarse", "fine"}));
  auto* path_delete = path->add_subcommand("delete", "delete one no run executed");
  auto* path_export = path->add_subcommand("export", "write a path's poses to a file");
  for (auto* sub : {path_get, path_delete, path_export}) {
    sub->add_option("name", path_name, "paths/{id} or the id")->required();
  }
  path_export->add_option("--format", export_format, "csv, json or ply")
      ->required()
      ->check(CLI::IsMember({"csv", "json", "ply"}));
  path_export->add_option("--out", export_out, "file to write")->required();

  // Localisation. As for teaching, the server checks the values (INVALID_ARGUMENT naming the
  // field); 0 and unset mean its defaults.
  auto* part = cli.add_subcommand(
      "part", "reference parts and localisations: teach, localise, show, list, delete, transfer");
  part->require_subcommand(1);
  std::string part_id, part_display_name, part_pose, coarse_pose, part_name, part_reference;
  std::string transfer_path, transfer_localisation, transfer_out;
  std::vector<std::string> part_paths;
  double part_sweep_speed = 0.0, max_rms_mm = 0.0, min_inlier_fraction = 0.0;
  int max_rounds = 0;
  bool part_detach = false, list_localisations = false;
  const auto part_detach_flag = [&](CLI::App* sub) {
    sub->add_flag("--detach", part_detach,
                  "start it detached from the lease (if the server allows it)");
  };
  auto* part_teach = part->add_subcommand(
      "teach-reference",
      "teach a reference part on the sample part: sweep its key areas with the laser (holds the "
      "lease; waits)");
  part_teach->add_option("--id", part_id,
                         "reference part id ([a-z][a-z0-9-]*); default from the time");
  part_teach->add_option("--name", part_display_name, "a name for people (default: the id)");
  part_teach
      ->add_option("--path", part_paths,
                   "a path taught on the part (paths/{id} or the id), one with no reference part "
                   "yet; repeat for more: all are linked to it, the first gives the default key "
                   "areas and part frame")
      ->required();
  auto* part_pose_opt = part_teach->add_option(
      "--pose", part_pose,
      "X,Y,Z (mm),QW,QX,QY,QZ: the part frame T_base_part (default: at the first path's first "
      "point, z up, x towards its last point)");
  part_teach->add_option("--sweep-speed-mm-per-s", part_sweep_speed,
                         "speed of the sweeps, 1 to 100 (default 20)");
  part_detach_flag(part_teach);
  auto* part_localise = part->add_subcommand(
      "localise",
      "localise the part against a reference part: sweep its key areas, register them, check "
      "the quality gate (holds the lease; waits)");
  part_localise->add_option("reference", part_reference, "referenceParts/{id} or the id")
      ->required();
  part_localise->add_option("--id", part_id,
                            "localisation id ([a-z][a-z0-9-]*); default from the time");
  auto* coarse_pose_opt = part_localise->add_option(
      "--coarse-pose", coarse_pose,
      "X,Y,Z (mm),QW,QX,QY,QZ: where the part frame is believed to be, T_base_part (default: "
      "the overhead camera's)");
  part_localise->add_option("--max-rms-mm", max_rms_mm,
                            "the gate's largest residual RMS of the inliers [mm], (0, 10] "
                            "(default 0.08)");
  part_localise->add_option("--min-inlier-fraction", min_inlier_fraction,
                            "the gate's smallest fraction of paired samples, [0, 1] "
                            "(default 0.5)");
  part_localise->add_option("--max-rounds", max_rounds,
                            "rounds of scan and registration at most, 1 to 4 (default 2)");
  part_detach_flag(part_localise);
  auto* part_show = part->add_subcommand("show", "one reference part or localisation");
  part_show->add_option("name", part_name, "referenceParts/{id} or the id, or localisations/{id}")
      ->required();
  auto* part_list =
      part->add_subcommand("list", "reference parts (or localisations), oldest first");
  auto* localisations_opt =
      part_list->add_flag("--localisations", list_localisations, "list the localisations");
  part_list
      ->add_option("--reference", part_reference,
                   "only the localisations of this reference part (referenceParts/{id} or "
                   "the id)")
      ->needs(localisations_opt);
  auto* part_delete = part->add_subcommand(
      "delete", "delete a reference part no path and no localisation refers to");
  part_delete->add_option("name", part_name, "referenceParts/{id} or the id")->required();
  auto* part_transfer = part->add_subcommand(
      "transfer", "a path taught on a reference part moved onto a localised part");
  part_transfer->add_option("path", transfer_path, "paths/{id} or the id")->required();
  part_transfer
      ->add_option("--localisation", transfer_localisation,
                   "a localisation against the path's reference part: localisations/{id} or "
                   "the id")
      ->required();
  part_transfer->add_option("--out", transfer_out,
                            "write every moved pose to this CSV file (as path export --format "
                            "csv)");
  auto* part_background = part->add_subcommand(
      "background",
      "take the overhead camera's image of the empty table for the coarse pose (holds the "
      "lease; waits)");
  part_background->add_option("--id", part_id,
                              "background id ([a-z][a-z0-9-]*); default from the time");
  part_detach_flag(part_background);

  // Execution. As for localisation, the server checks the values (INVALID_ARGUMENT naming the
  // field); 0 and unset mean its defaults. The words of --mode and --tool are checked here, so
  // that no value the proto does not define is ever sent.
  auto* runc = cli.add_subcommand("run", "path execution and its runs: execute, show, list, watch");
  runc->require_subcommand(1);
  std::string run_path, run_localisation, run_mode, run_tool, run_edge_model, run_id, run_name;
  std::string run_plot, run_operation, run_list_path;
  double run_speed = 0.0, run_blend = 0.0, run_approach = 0.0, run_rate = 0.0;
  bool run_detach = false, run_no_wait = false, run_samples = false;
  auto* run_execute = runc->add_subcommand(
      "execute",
      "execute a path with the tool while the laser measures the tracking error (holds the "
      "lease; waits)");
  run_execute->add_option("path", run_path, "the path: paths/{id} or the id")->required();
  run_execute->add_option("--localisation", run_localisation,
                          "move the path onto this localised part: localisations/{id} or the id "
                          "(default: the path as taught)");
  run_execute->add_option("--speed", run_speed, "tool-tip speed [mm/s], (0, 100] (default 10)");
  run_execute->add_option("--mode", run_mode, "blended (default) or point-to-point")
      ->check(CLI::IsMember({"blended", "point-to-point"}));
  run_execute
      ->add_option("--tool", run_tool,
                   "calibration (default: the active tool calibration) or drawing (the tool's "
                   "mounting drawing)")
      ->check(CLI::IsMember({"calibration", "drawing"}));
  run_execute->add_option("--blend", run_blend,
                          "blended: the corner blend [mm], [0, 25] (default: a third of the "
                          "poses' median spacing)");
  run_execute->add_option("--approach", run_approach,
                          "approach and retract distance along the tool's axis [mm], [5, 200] "
                          "(default 30)");
  run_execute->add_option("--rate", run_rate,
                          "profiles per second of the measurement [Hz] (default: the speed over "
                          "0.1 mm, within 10 to 250)");
  run_execute->add_option("--edge-model", run_edge_model,
                          "the edge model of the measurement: edgeModels/{id} or the id "
                          "(default: the path's own)");
  run_execute->add_option("--id", run_id, "run id ([a-z][a-z0-9-]*); default from the time");
  run_execute->add_flag("--detach", run_detach,
                        "start it detached from the lease (if the server allows it)");
  run_execute->add_flag("--no-wait", run_no_wait,
                        "print the operation at once (needs --detach or --lease-id)");
  auto* run_show = runc->add_subcommand("show", "one run and its tracking error");
  run_show->add_option("run", run_name, "runs/{id} or the id")->required();
  run_show->add_flag("--samples", run_samples, "also print the tracking-error series");
  run_show->add_option("--plot", run_plot,
                       "draw the tracking error along the path to this PNG file");
  auto* run_list = runc->add_subcommand("list", "runs, oldest first");
  run_list->add_option("--path", run_list_path, "only the runs of this path: paths/{id} or the id");
  auto* run_watch = runc->add_subcommand(
      "watch", "print the running execution's tracking error as it is measured, until it ends");
  run_watch->add_option("operation", run_operation,
                        "the execution's operation: operations/{id} or the id (default: the "
                        "one running)");

  try {
    cli.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return cli.exit(e) == 0 ? 0 : kExitUsage;
  }
  if (options.client_name.empty()) return Usage("--client-name must not be empty");

  if (*scanner_profile && profile_json) options.json = true;
  cellctl::Client client(options);
  if (*info) return client.Info();
  if (*state) return client.State();
  if (*health) return client.Health();
  if (*backup) return client.Backup(backup_id);
  if (*lease_hold) return client.LeaseHold(hold_s);
  if (*lease_status) return client.LeaseStatus();
  if (*list) return client.List(filter, page_size);
  if (*get) return client.Get(name);
  if (*wait) return client.Wait(name, for_s);
  if (*watch) return client.Watch(name);
  if (*cancel) return client.Cancel(name);
  if (*robot_state) return client.RobotState();
  if (*robot_stream) return client.RobotStream(count, decimation);
  if (*robot_move) {
    v1::MoveToRequest request;
    std::vector<double> v;
    if (*joints_opt) {
      if (!cellctl::ParseNumbers(joints_deg, 6, v)) {
        return Usage("--joints-deg needs 6 numbers: J1,..,J6");
      }
      for (double q : v) request.mutable_joints()->add_positions_deg(q);
    } else if (*pose_opt) {
      if (!ParsePose("--pose", pose_text, request.mutable_base_tool_pose())) return kExitUsage;
    } else {
      return Usage("robot move needs --joints-deg or --pose");
    }
    // Without waiting, cellctl's lease ends at once and with it an attached move.
    if (no_wait && !detach) return Usage("--no-wait needs --detach (the move ends with the lease)");
    request.set_kind(linear ? v1::MOTION_KIND_LINEAR : v1::MOTION_KIND_JOINT);
    request.set_speed_mm_per_s(speed_mm_per_s);
    request.set_speed_fraction(speed_fraction);
    return client.RobotMove(request, !no_wait, detach);
  }
  if (*robot_jog) {
    v1::JogRequest request;
    request.set_hold_ms(hold_ms);
    const bool joint_axis = axis[0] == 'j';
    if ((frame == "joint") != joint_axis) {
      return Usage("--frame joint goes with --axis j1..j6, base and tool with x..rz");
    }
    if (joint_axis) {
      request.set_frame(v1::JOG_FRAME_JOINT);
      for (int i = 1; i <= 6; ++i) {
        request.add_joint_speeds_deg_per_s(axis == "j" + std::to_string(i) ? speed : 0.0);
      }
    } else {
      request.set_frame(frame == "base" ? v1::JOG_FRAME_BASE : v1::JOG_FRAME_TOOL);
      auto* lin = request.mutable_linear_velocity();
      auto* ang = request.mutable_angular_velocity();
      if (axis == "x") lin->set_x_mm_per_s(speed);
      if (axis == "y") lin->set_y_mm_per_s(speed);
      if (axis == "z") lin->set_z_mm_per_s(speed);
      if (axis == "rx") ang->set_x_deg_per_s(speed);
      if (axis == "ry") ang->set_y_deg_per_s(speed);
      if (axis == "rz") ang->set_z_deg_per_s(speed);
    }
    return client.RobotJog(request, jog_duration_s);
  }
  if (*robot_stop) return client.RobotStop();
  if (*robot_reset) return client.RobotReset();
  if (*robot_tool) {
    v1::SetToolRequest request;
    if (!ParsePose("--pose", tool_text, request.mutable_wrist_tool_pose())) return kExitUsage;
    return client.RobotTool(request);
  }
  if (*sim_truth) return client.SimTruth();
  if (*sim_fault) {
    static const std::map<std::string, v1::RobotFault> kFaults = {
        {"protective-stop", v1::ROBOT_FAULT_PROTECTIVE_STOP},
        {"estop-press", v1::ROBOT_FAULT_EMERGENCY_STOP_PRESS},
        {"estop-release", v1::ROBOT_FAULT_EMERGENCY_STOP_RELEASE},
        {"link-loss", v1::ROBOT_FAULT_LINK_LOSS},
        {"link-restore", v1::ROBOT_FAULT_LINK_RESTORE},
        {"latency-spike", v1::ROBOT_FAULT_LATENCY_SPIKE}};
    v1::InjectRobotFaultRequest request;
    request.set_fault(kFaults.at(fault));
    request.set_latency_ms(latency_ms);
    request.set_window_ms(window_ms);
    request.set_reason(fault_reason);
    return client.SimFault(request);
  }
  if (*sim_clock) {
    v1::SetSimClockRequest request;
    const bool set = *factor_opt || pause || free_running;
    request.set_free_running(free_running);
    request.set_real_time_factor(pause ? 0.0 : std::max(factor, 0.0));
    return client.SimClock(set, request);
  }
  if (*sim_step) return client.SimStep(cycles);
  if (*sim_sensors) return client.SimSensors();
  if (*sim_place) {
    v1::PlacePartRequest request;
    if (*place_pose_opt) {
      if (!ParsePose("--pose", place_pose, request.mutable_world_part_pose())) return kExitUsage;
    } else {
      request.set_random_seed(*seed_opt ? place_seed : std::random_device{}());
    }
    return client.SimPlacePart(request);
  }
  if (*sim_scanner_fault) {
    static const std::map<std::string, v1::ScannerFault> kScannerFaults = {
        {"disconnect", v1::SCANNER_FAULT_DISCONNECT},
        {"reconnect", v1::SCANNER_FAULT_RECONNECT},
        {"dropout", v1::SCANNER_FAULT_DROPOUT_BURST},
        {"noise", v1::SCANNER_FAULT_NOISE_LEVEL}};
    v1::InjectScannerFaultRequest request;
    request.set_fault(kScannerFaults.at(scanner_fault));
    request.set_duration_ms(fault_duration_ms);
    request.set_noise_sigma_mm(fault_sigma_mm);
    return client.SimScannerFault(request);
  }
  if (*scanner_profile) return client.ScannerProfile();
  if (*scanner_start) return client.ScannerStart(rate_hz);
  if (*scanner_stop) return client.ScannerStop();
  if (*scanner_trigger) return client.ScannerTrigger(wait_for_pose);
  if (*scanner_record) {
    return client.ScannerRecord(record_out, record_count, kScanFormats.at(record_format));
  }
  if (*scanner_scan) {
    v1::ScanRequest request;
    if (!ParsePose("--to", scan_to, request.mutable_base_tool_pose())) return kExitUsage;
    request.set_speed_mm_per_s(scan_speed_mm_per_s);
    request.set_rate_hz(scan_rate_hz);
    return client.ScannerScan(request, scan_out, kScanFormats.at(scan_format), scan_detach);
  }
  if (*camera_snapshot) return client.CameraSnapshot(camera_id, camera_out);
  if (*cal_laser) {
    v1::CalibrateLaserRequest request;
    request.set_calibration_id(cal_id);
    request.set_display_name(cal_name);
    if (*ball_center_opt &&
        !ParseVector("--ball-center-mm", ball_center, request.mutable_ball_center_mm())) {
      return kExitUsage;
    }
    request.set_ball_diameter_mm(ball_diameter_mm);
    request.set_field_positions(field_positions);
    request.set_orientations(orientations);
    request.set_max_tilt_deg(max_tilt_deg);
    request.set_sweep_speed_mm_per_s(sweep_speed);
    request.set_scanner_rate_hz(scanner_rate_hz);
    request.set_keep_current(keep_current);
    return client.CalibrateLaser(request, cal_detach);
  }
  if (*cal_tool) {
    v1::CalibrateToolRequest request;
    request.set_calibration_id(cal_id);
    request.set_display_name(cal_name);
    if (*station_opt && !ParseVector("--station-mm", station, request.mutable_station_mm())) {
      return kExitUsage;
    }
    request.set_small_rotations(small_rotations);
    request.set_small_rotation_deg(small_rotation_deg);
    request.set_large_rotations(large_rotations);
    request.set_large_rotation_deg(large_rotation_deg);
    request.set_servo_tolerance_px(servo_tolerance_px);
    request.set_keep_current(keep_current);
    return client.CalibrateTool(request, cal_detach);
  }
  if (*cal_overhead) {
    v1::CalibrateOverheadCameraRequest request;
    request.set_calibration_id(cal_id);
    request.set_display_name(cal_name);
    request.set_keep_current(keep_current);
    return client.CalibrateOverhead(request, cal_detach);
  }
  if (*cal_verify) {
    v1::VerifyCalibrationRequest request;
    if (*verify_name_opt) {
      request.set_name(cellctl::CalibrationName(verify_name));
    } else if (!verify_kind.empty()) {
      request.set_kind(*cellctl::CalibrationKindFromWord(verify_kind));
    } else {
      return Usage("calibrate verify needs NAME or --kind laser|tool");
    }
    request.set_tolerance_mm(tolerance_mm);
    return client.VerifyCalibration(request, cal_detach);
  }
  if (*cal_list) {
    return client.CalibrationList(list_kind.empty() ? v1::CALIBRATION_KIND_UNSPECIFIED
                                                    : *cellctl::CalibrationKindFromWord(list_kind));
  }
  if (*cal_show) return client.CalibrationShow(calibration_name);
  if (*cal_activate) return client.CalibrationActivate(calibration_name);
  if (*cal_delete) return client.CalibrationDelete(calibration_name);
  if (*model_create) {
    v1::CreateEdgeModelRequest request;
    request.set_edge_model_id(model_id);
    request.set_display_name(model_display_name);
    request.set_type(*cellctl::EdgeTypeFromWord(model_type));
    request.set_region_y_min_mm(region[0]);
    request.set_region_y_max_mm(region[1]);
    return client.ModelCreate(request);
  }
  if (*model_get) return client.ModelGet(model_name);
  if (*model_list) return client.ModelList();
  if (*model_delete) return client.ModelDelete(model_name);
  if (*teach_locate) {
    v1::LocateEdgeRequest request;
    request.set_edge_model(cellctl::EdgeModelName(locate_model));
    if (!search.empty()) {
      // Both 0 on the wire means the whole profile: a window must have some width.
      if (!(search[1] > search[0])) return Usage("--search needs Y_MIN < Y_MAX");
      request.set_search_y_min_mm(search[0]);
      request.set_search_y_max_mm(search[1]);
    }
    return client.TeachLocate(request, locate_png);
  }
  if (*teach_coarse) {
    v1::TeachCoarsePathRequest request;
    request.set_path_id(teach_id);
    request.set_display_name(teach_display_name);
    request.set_edge_model(cellctl::EdgeModelName(coarse_model));
    if (*start_pose_opt &&
        !ParsePose("--start-pose", start_pose, request.mutable_start_tool_pose())) {
      return kExitUsage;
    }
    if (!direction.empty()) request.set_direction(*cellctl::TravelDirectionFromWord(direction));
    request.set_spacing_mm(coarse_spacing_mm);
    request.set_max_length_mm(max_length_mm);
    request.set_step_speed_fraction(step_speed_fraction);
    if (!ambiguity.empty()) {
      request.set_ambiguity(ambiguity == "ask" ? v1::AMBIGUITY_RULE_ASK
                                               : v1::AMBIGUITY_RULE_NEAREST);
    }
    return client.TeachCoarse(request, teach_detach);
  }
  if (*teach_fine) {
    v1::TeachFinePathRequest request;
    request.set_path_id(teach_id);
    request.set_display_name(teach_display_name);
    request.set_coarse_path(cellctl::PathName(coarse_path));
    if (!fine_mode.empty()) request.set_mode(*cellctl::FineTeachModeFromWord(fine_mode));
    request.set_speed_mm_per_s(fine_speed);
    request.set_rate_hz(fine_rate_hz);
    request.set_spacing_mm(fine_spacing_mm);
    request.set_smoothing_mm(smoothing_mm);
    request.set_look_spacing_mm(look_spacing_mm);
    if (!fine_direction.empty()) {
      request.set_direction(*cellctl::TravelDirectionFromWord(fine_direction));
    }
    return client.TeachFine(request, teach_detach);
  }
  if (*session_create) {
    v1::CreateTeachingSessionRequest request;
    request.set_teaching_session_id(session_id);
    request.set_edge_model(cellctl::EdgeModelName(session_model));
    return client.SessionCreate(request);
  }
  if (*session_get) return client.SessionGet(session_name);
  if (*session_delete) return client.SessionDelete(session_name);
  if (*session_locate) return client.SessionLocate(session_name, session_png);
  if (*session_choose) return client.SessionChoose(session_name, candidate_index);
  if (*session_align) {
    v1::AlignSensorRequest request;
    request.set_name(cellctl::SessionName(session_name));
    request.set_pass_half_length_mm(half_length_mm);
    request.set_keep_position(keep_position);
    return client.SessionAlign(request);
  }
  if (*session_record) {
    v1::RecordPointRequest request;
    request.set_name(cellctl::SessionName(session_name));
    if (!record_orientation.empty()) {
      request.set_orientation(*cellctl::RecordOrientationFromWord(record_orientation));
    }
    if (!record_rotation.empty()) {
      request.set_rotation_x_deg(record_rotation[0]);
      request.set_rotation_y_deg(record_rotation[1]);
      request.set_rotation_z_deg(record_rotation[2]);
    }
    return client.SessionRecord(request);
  }
  if (*session_finish) {
    v1::FinishTeachingSessionRequest request;
    request.set_name(cellctl::SessionName(session_name));
    request.set_path_id(finish_path_id);
    request.set_display_name(finish_display_name);
    return client.SessionFinish(request);
  }
  if (*path_get) return client.PathGet(path_name);
  if (*path_list) {
    return client.PathList(path_kind.empty() ? v1::PATH_KIND_UNSPECIFIED
                                             : *cellctl::PathKindFromWord(path_kind));
  }
  if (*path_delete) return client.PathDelete(path_name);
  if (*path_export) {
    return client.PathExport(path_name, *cellctl::PathFormatFromWord(export_format), export_out);
  }
  if (*part_teach) {
    v1::CreateReferencePartRequest request;
    request.set_reference_part_id(part_id);
    request.set_display_name(part_display_name);
    for (const std::string& p : part_paths) request.add_paths(cellctl::PathName(p));
    if (*part_pose_opt && !ParsePose("--pose", part_pose, request.mutable_part_pose())) {
      return kExitUsage;
    }
    request.set_sweep_speed_mm_per_s(part_sweep_speed);
    return client.PartTeachReference(request, part_detach);
  }
  if (*part_localise) {
    v1::LocalisePartRequest request;
    request.set_localisation_id(part_id);
    request.set_reference_part(cellctl::ReferencePartName(part_reference));
    if (*coarse_pose_opt &&
        !ParsePose("--coarse-pose", coarse_pose, request.mutable_coarse_part_pose())) {
      return kExitUsage;
    }
    request.mutable_gate()->set_max_rms_mm(max_rms_mm);
    request.mutable_gate()->set_min_inlier_fraction(min_inlier_fraction);
    request.set_max_rounds(max_rounds);
    return client.PartLocalise(request, part_detach);
  }
  if (*part_show) return client.PartShow(part_name);
  if (*part_list) return client.PartList(list_localisations, part_reference);
  if (*part_delete) return client.PartDelete(part_name);
  if (*part_transfer) {
    return client.PartTransfer(transfer_path, transfer_localisation, transfer_out);
  }
  if (*part_background) {
    v1::CaptureTableBackgroundRequest request;
    request.set_table_background_id(part_id);
    return client.PartBackground(request, part_detach);
  }
  if (*run_execute) {
    // Without waiting, cellctl's own lease ends at once and with it an attached execution.
    if (run_no_wait && !run_detach && options.lease_id.empty()) {
      return Usage("--no-wait needs --detach or --lease-id (the execution ends with the lease)");
    }
    v1::ExecutePathRequest request;
    request.set_run_id(run_id);
    request.set_path(cellctl::PathName(run_path));
    if (!run_localisation.empty()) {
      request.set_localisation(cellctl::LocalisationName(run_localisation));
    }
    if (!run_mode.empty()) request.set_mode(*cellctl::MotionModeFromWord(run_mode));
    if (!run_tool.empty()) request.set_tool(*cellctl::ToolSourceFromWord(run_tool));
    request.set_speed_mm_per_s(run_speed);
    request.set_blend_radius_mm(run_blend);
    request.set_approach_mm(run_approach);
    request.set_rate_hz(run_rate);
    if (!run_edge_model.empty()) request.set_edge_model(cellctl::EdgeModelName(run_edge_model));
    return client.RunExecute(request, !run_no_wait, run_detach);
  }
  if (*run_show) return client.RunShow(run_name, run_samples, run_plot);
  if (*run_list) return client.RunList(run_list_path);
  if (*run_watch) return client.RunWatch(run_operation);
  return kExitUsage;
}

int main(int argc, char** argv) {
  try {
    return Run(argc, argv);
  } catch (const std::exception& e) {
    std::cerr << "cellctl: " << e.what() << "\n";
    return 1;
  }
}
