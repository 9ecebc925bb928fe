// cellctl's localisation commands (`part teach-reference|localise|show|list|delete|transfer|
// background`) and the text forms of reference parts, localisations and table backgrounds.

#include "part.h"

#include <cstdint>
#include <fstream>
#include <iostream>
#include <string_view>
#include <utility>

#include <fmt/format.h>

#include "calibrate.h"
#include "client.h"
#include "output.h"
#include "teach.h"

namespace cellctl {

namespace v1 = cell::v1;

namespace {

constexpr std::string_view kLocalisations = "localisations/";

std::string VectorText(double x, double y, double z, int precision) {
  return fmt::format("[{:.{}f}, {:.{}f}, {:.{}f}]", x, precision, y, precision, z, precision);
}

std::string PositionText(const v1::Vector3Mm& v) {
  return VectorText(v.x_mm(), v.y_mm(), v.z_mm(), 4) + " mm";
}

std::string RpyText(const v1::Quaternion& q) {
  const auto rpy = RpyDeg(q);
  return VectorText(rpy[0], rpy[1], rpy[2], 4) + " deg";
}

// A pose as the calibration report prints one: what it is, then its position, its roll, pitch
// and yaw and its quaternion, each on a line of its own.
void PrintPose(const std::string& heading, const std::string& label, const v1::Pose& p) {
  const auto& q = p.orientation();
  std::cout << fmt::format("{:<15}{}\n", heading, label) << "  position     "
            << PositionText(p.position()) << "\n"
            << "  rpy          " << RpyText(q) << "\n"
            << "  quaternion   "
            << fmt::format("({:.6f}, {:.6f}, {:.6f}, {:.6f})", q.w(), q.x(), q.y(), q.z()) << "\n";
}

// The names, comma-separated; "-" for none.
std::string Joined(const google::protobuf::RepeatedPtrField<std::string>& names) {
  return names.empty() ? std::string("-") : fmt::format("{}", fmt::join(names, ", "));
}

std::string OrDash(const std::string& s) { return s.empty() ? std::string("-") : s; }

// "  \"display name\"" after a resource name, unless it only repeats the id.
std::string DisplaySuffix(const std::string& name, const std::string& display_name) {
  const auto slash = name.find('/');
  if (display_name.empty() || (slash != std::string::npos &&
                               name.compare(slash + 1, std::string::npos, display_name) == 0)) {
    return "";
  }
  return "  \"" + display_name + "\"";
}

std::string CoarseSourceWord(v1::CoarseSource source) {
  switch (source) {
    case v1::COARSE_SOURCE_GIVEN:
      return "given";
    case v1::COARSE_SOURCE_OVERHEAD_CAMERA:
      return "overhead camera";
    case v1::COARSE_SOURCE_UNSPECIFIED:
      return "unspecified";
    default:
      return std::to_string(static_cast<int>(source));
  }
}

std::string SilhouetteText(const v1::ReferencePart& p) {
  if (!p.has_silhouette()) return "none";
  return fmt::format("{:.1f} mm^2{}", p.silhouette_area_mm2(),
                     p.silhouette_symmetric() ? ", symmetric (both orientations are tried)" : "");
}

// The view direction of a key area (its laser's z) in the part frame.
std::string ViewText(const v1::Quaternion& q) {
  const double n2 = q.w() * q.w() + q.x() * q.x() + q.y() * q.y() + q.z() * q.z();
  const double s = n2 > 0.0 ? 2.0 / n2 : 0.0;
  return VectorText(s * (q.x() * q.z() + q.w() * q.y()), s * (q.y() * q.z() - q.w() * q.x()),
                    1.0 - s * (q.x() * q.x() + q.y() * q.y()), 4);
}

void PrintScans(const google::protobuf::RepeatedPtrField<v1::KeyAreaScan>& scans) {
  for (const auto& s : scans) {
    std::cout << fmt::format("  {:<16} {:>6} profiles, {} without pose, {} points\n",
                             s.key_area_id(), s.profile_count(), s.unpaired_count(),
                             s.point_count());
  }
}

}  // namespace

std::string ReferencePartName(const std::string& name_or_id) {
  return name_or_id.find('/') == std::string::npos ? "referenceParts/" + name_or_id : name_or_id;
}

std::string LocalisationName(const std::string& name_or_id) {
  return name_or_id.find('/') == std::string::npos ? std::string(kLocalisations) + name_or_id
                                                   : name_or_id;
}

bool IsLocalisationName(const std::string& name) { return name.rfind(kLocalisations, 0) == 0; }

// --- text forms -------------------------------------------------------------------------------

void PrintReferencePart(const v1::ReferencePart& p) {
  std::cout << "reference part " << p.name() << DisplaySuffix(p.name(), p.display_name()) << "\n";
  PrintPose("part pose", "T_base_part", p.part_pose());
  std::cout << "key areas      " << p.key_areas_size() << " (laser poses in the part frame)\n";
  for (const auto& a : p.key_areas()) {
    std::cout << fmt::format(
        "  {:<16} laser at {}, view {}, rpy {}\n"
        "  {:<16} sweep {:.3f} mm every {:.3f} mm, stand-off {:.3f} mm, depth window {:.3f} mm\n",
        a.key_area_id(), PositionText(a.laser_pose().position()),
        ViewText(a.laser_pose().orientation()), RpyText(a.laser_pose().orientation()), "",
        a.length_mm(), a.spacing_mm(), a.standoff_mm(), a.depth_window_mm());
  }
  std::cout << "silhouette     " << SilhouetteText(p) << "\n"
            << "scans          " << p.reference_scans_size_bytes() << " bytes"
            << (p.reference_scans().empty() ? "" : " (included)") << "\n"
            << "calibrations   " << Joined(p.calibrations()) << "\n"
            << "produced by    " << OrDash(p.produced_by()) << "\n"
            << "created        " << TimeText(p.create_time()) << "\n";
}

void PrintReferencePartLine(const v1::ReferencePart& p) {
  std::cout << fmt::format("{}  {} key areas  {} bytes of scans  silhouette {}  {}  {}\n", p.name(),
                           p.key_areas_size(), p.reference_scans_size_bytes(),
                           p.has_silhouette() ? "yes" : "no", TimeText(p.create_time()),
                           p.display_name());
}

void PrintLocalisation(const v1::Localisation& l) {
  std::cout << "localisation   " << l.name() << "\n"
            << "reference part " << l.reference_part() << "\n";
  PrintPose("part pose", "T_base_part (found)", l.part_pose());
  std::cout << "coarse pose    " << PoseText(l.coarse_part_pose()) << "\n"
            << "coarse source  " << CoarseSourceWord(l.coarse_source());
  if (l.coarse_source() == v1::COARSE_SOURCE_OVERHEAD_CAMERA) {
    std::cout << fmt::format(", score {:.4f}", l.coarse_score())
              << (l.coarse_symmetric() ? " (symmetric: both orientations tried)" : "");
  }
  std::cout << "\n"
            << fmt::format("correction     {:.4f} mm, {:.4f} deg from the coarse pose\n",
                           l.translation_correction_mm(), l.rotation_correction_deg())
            << fmt::format("rms residual   {:.4f} mm\n", l.rms_mm())
            << fmt::format("inliers        {:.4f} of the samples\n", l.inlier_fraction())
            << "iterations     " << l.iterations() << ", "
            << (l.converged() ? "converged" : "not converged")
            << (l.degenerate() ? ", degenerate" : "") << "\n"
            << fmt::format("condition      {:.3e}\n", l.condition()) << "calibrations   "
            << Joined(l.calibrations()) << "\n"
            << "produced by    " << OrDash(l.produced_by()) << "\n"
            << "created        " << TimeText(l.create_time()) << "\n";
}

void PrintLocalisationLine(const v1::Localisation& l) {
  std::cout << fmt::format("{}  {}  {}  rms {:.4f} mm  {}  {}\n", l.name(), l.reference_part(),
                           PositionText(l.part_pose().position()), l.rms_mm(),
                           CoarseSourceWord(l.coarse_source()), TimeText(l.create_time()));
}

void PrintReferencePartResult(const v1::CreateReferencePartResult& r) {
  PrintReferencePart(r.reference_part());
  std::cout << "scans of       " << r.scans_size() << " key areas\n";
  PrintScans(r.scans());
  std::cout << fmt::format("condition      {:.3e} (weakest direction against the strongest)\n",
                           r.condition())
            << "linked paths   " << Joined(r.linked_paths()) << "\n"
            << "cell time      " << SecondsText(r.cell_time()) << "\n";
}

void PrintLocalisePartResult(const v1::LocalisePartResult& r) {
  PrintLocalisation(r.localisation());
  std::cout << "rounds         " << r.rounds_size() << "\n";
  for (int i = 0; i < r.rounds_size(); ++i) {
    const auto& round = r.rounds(i);
    std::int64_t profiles = 0, points = 0;
    for (const auto& s : round.scans()) {
      profiles += s.profile_count();
      points += s.point_count();
    }
    std::cout << fmt::format(
        "  {}  from {}: {} key areas, {} profiles, {} points; {}, {} iterations, rms {:.4f} mm, "
        "inliers {:.4f}; moved the key areas by {:.4f} mm\n",
        i + 1, PositionText(round.start_part_pose().position()), round.scans_size(), profiles,
        points, round.converged() ? "converged" : "not converged", round.iterations(),
        round.rms_mm(), round.inlier_fraction(), round.correction_mm());
  }
  std::cout << "key area fits  " << r.key_area_fits_size() << " (at the found pose)\n";
  for (const auto& f : r.key_area_fits()) {
    std::cout << fmt::format("  {:<16} {:>7} points, {:>7} inliers ({:.4f}), rms {:.4f} mm\n",
                             f.key_area_id(), f.point_count(), f.inlier_count(),
                             f.inlier_fraction(), f.rms_mm());
  }
  std::cout << "cell time      " << SecondsText(r.cell_time()) << "\n";
}

void PrintTableBackground(const v1::TableBackground& b) {
  std::cout << "background     " << b.name() << "\n"
            << "image          " << b.width_px() << "x" << b.height_px() << " px\n"
            << "calibration    " << OrDash(b.calibration()) << "\n"
            << "produced by    " << OrDash(b.produced_by()) << "\n"
            << "created        " << TimeText(b.create_time()) << "\n";
}

// --- the commands -----------------------------------------------------------------------------

int Client::PartTeachReference(const v1::CreateReferencePartRequest& request, bool detach) {
  return RunProcedure<v1::CreateReferencePartResult>(
      *localisation_, &v1::LocalisationService::Stub::CreateReferencePart, request, detach,
      [](const v1::CreateReferencePartResult& r) {
        PrintReferencePartResult(r);
        return kExitOk;
      });
}

int Client::PartLocalise(const v1::LocalisePartRequest& request, bool detach) {
  return RunProcedure<v1::LocalisePartResult>(*localisation_,
                                              &v1::LocalisationService::Stub::LocalisePart, request,
                                              detach, [](const v1::LocalisePartResult& r) {
                                                PrintLocalisePartResult(r);
                                                return kExitOk;
                                              });
}

int Client::PartBackground(const v1::CaptureTableBackgroundRequest& request, bool detach) {
  return RunProcedure<v1::CaptureTableBackgroundResult>(
      *localisation_, &v1::LocalisationService::Stub::CaptureTableBackground, request, detach,
      [](const v1::CaptureTableBackgroundResult& r) {
        PrintTableBackground(r.table_background());
        return kExitOk;
      });
}

int Client::PartShow(const std::string& name) {
  if (IsLocalisationName(name)) {
    v1::GetLocalisationRequest request;
    request.set_name(name);
    return Call(*localisation_, &v1::LocalisationService::Stub::GetLocalisation, request,
                [](const v1::GetLocalisationResponse& r) { PrintLocalisation(r.localisation()); });
  }
  v1::GetReferencePartRequest request;
  request.set_name(ReferencePartName(name));
  return Call(
      *localisation_, &v1::LocalisationService::Stub::GetReferencePart, request,
      [](const v1::GetReferencePartResponse& r) { PrintReferencePart(r.reference_part()); });
}

int Client::PartList(bool localisations, const std::string& reference) {
  if (!localisations) {
    v1::ListReferencePartsRequest request;
    v1::ListReferencePartsResponse all;
    do {
      grpc::ClientContext context;
      Deadline(context);
      v1::ListReferencePartsResponse page;
      if (const auto status = localisation_->ListReferenceParts(&context, request, &page);
          !status.ok()) {
        return Fail(status);
      }
      for (auto& p : *page.mutable_reference_parts()) *all.add_reference_parts() = std::move(p);
      request.set_page_token(page.next_page_token());
    } while (!request.page_token().empty());
    if (options_.json) {
      PrintJson(all);
      return kExitOk;
    }
    if (all.reference_parts().empty()) std::cout << "(no reference parts)\n";
    for (const auto& p : all.reference_parts()) PrintReferencePartLine(p);
    return kExitOk;
  }
  v1::ListLocalisationsRequest request;
  if (!reference.empty()) request.set_reference_part(ReferencePartName(reference));
  v1::ListLocalisationsResponse all;
  do {
    grpc::ClientContext context;
    Deadline(context);
    v1::ListLocalisationsResponse page;
    if (const auto status = localisation_->ListLocalisations(&context, request, &page);
        !status.ok()) {
      return Fail(status);
    }
    for (auto& l : *page.mutable_localisations()) *all.add_localisations() = std::move(l);
    request.set_page_token(page.next_page_token());
  } while (!request.page_token().empty());
  if (options_.json) {
    PrintJson(all);
    return kExitOk;
  }
  if (all.localisations().empty()) std::cout << "(no localisations)\n";
  for (const auto& l : all.localisations()) PrintLocalisationLine(l);
  return kExitOk;
}

int Client::PartDelete(const std::string& name) {
  if (name.rfind("localisations/", 0) == 0) {
    v1::DeleteLocalisationRequest request;
    request.set_name(name);
    return Call(*localisation_, &v1::LocalisationService::Stub::DeleteLocalisation, request,
                [&](const v1::DeleteLocalisationResponse&) {
                  std::cout << "deleted        " << request.name() << "\n";
                });
  }
  v1::DeleteReferencePartRequest request;
  request.set_name(ReferencePartName(name));
  return Call(*localisation_, &v1::LocalisationService::Stub::DeleteReferencePart, request,
              [&](const v1::DeleteReferencePartResponse&) {
                std::cout << "deleted        " << request.name() << "\n";
              });
}

int Client::PartTransfer(const std::string& path, const std::string& localisation,
                         const std::string& out) {
  v1::TransferPathRequest request;
  request.set_path(PathName(path));
  request.set_localisation(LocalisationName(localisation));
  v1::TransferPathResponse response;
  {
    grpc::ClientContext context;
    // A long fine path is many poses.
    Deadline(context, 30.0);
    if (const auto status = localisation_->TransferPath(&context, request, &response);
        !status.ok()) {
      return Fail(status);
    }
  }
  const int count = response.feature_poses_size();
  if (!out.empty()) {
    // The moved poses as `path export --format csv` writes a path's.
    v1::Path moved;
    moved.set_name(request.path());
    moved.set_pose_count(count);
    *moved.mutable_feature_poses() = response.feature_poses();
    std::ofstream file(out, std::ios::trunc);
    if (!file) return Complain("cannot write " + out, kExitServerError);
    WritePath(file, moved, PathFormat::kCsv);
    file.close();
    if (!file) return Complain("cannot write " + out, kExitServerError);
    if (!options_.json) {
      std::cout << "wrote " << out << "  (" << count << " poses of " << request.path()
                << " moved onto " << request.localisation() << ")\n";
    }
    return kExitOk;
  }
  if (options_.json) {
    PrintJson(response);
    return kExitOk;
  }
  std::cout << "transferred    " << count << " poses of " << request.path() << " onto "
            << request.localisation() << "\n";
  if (count == 0) return kExitOk;
  std::cout << "first pose     " << PoseText(response.feature_poses(0)) << "\n"
            << "last pose      " << PoseText(response.feature_poses(count - 1)) << "\n"
            << "(every pose: cellctl part transfer " << request.path() << " --localisation "
            << request.localisation() << " --out FILE.csv)\n";
  return kExitOk;
}

}  // namespace cellctl
