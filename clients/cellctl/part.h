#pragma once

// The localisation vocabulary of cellctl's `part` commands: the names of reference parts and
// localisations, and the text forms of reference parts, localisation records, the results of a
// reference teach and of a localisation, and table backgrounds. The commands themselves are
// Client methods (client.h), defined in part.cpp.
//
// Frames and units: a reference part's and a localised part's pose is T_base_part in the robot's
// base frame, a key area's laser pose T_part_laser in the part frame [mm]; orientations are
// printed as roll, pitch, yaw (R = Rz Ry Rx, calibrate.h's RpyDeg) [deg] and as the quaternion.

#include <string>

#include "cell/v1/localisation_service.pb.h"

namespace cellctl {

/// "referenceParts/{id}" from a resource name (returned as is) or a bare id.
std::string ReferencePartName(const std::string& name_or_id);
/// "localisations/{id}" from a resource name (returned as is) or a bare id.
std::string LocalisationName(const std::string& name_or_id);
/// Whether `name` names a localisation ("localisations/..."): `part show` reads those with
/// GetLocalisation, anything else as a reference part.
bool IsLocalisationName(const std::string& name);

/// A reference part: name, part pose, every key area (its laser pose in the part frame, sweep
/// length, spacing, stand-off and depth window), the silhouette, the size of its scans, the
/// calibrations, what produced it and when.
void PrintReferencePart(const cell::v1::ReferencePart& p);
/// One line: name, key areas, scan size, silhouette, creation time, display name.
void PrintReferencePartLine(const cell::v1::ReferencePart& p);
/// A stored localisation: name, reference part, the part pose found, the coarse pose and where
/// it came from (and the camera's score), the correction of the coarse pose, residual, inlier
/// fraction, iterations, conditioning, calibrations, what produced it and when.
void PrintLocalisation(const cell::v1::Localisation& l);
/// One line: name, reference part, position found, residual, coarse source, creation time.
void PrintLocalisationLine(const cell::v1::Localisation& l);
/// A reference teach: the stored reference part, each key area as scanned (profiles, without
/// pose, points), the conditioning, the linked paths and the cell time.
void PrintReferencePartResult(const cell::v1::CreateReferencePartResult& r);
/// A localisation: the stored record, every round (its start pose, scans, registration and the
/// largest move of a key area), each key area's fit and the cell time.
void PrintLocalisePartResult(const cell::v1::LocalisePartResult& r);
/// A table background: name, image size, the overhead calibration, what produced it and when.
void PrintTableBackground(const cell::v1::TableBackground& b);

}  // namespace cellctl
