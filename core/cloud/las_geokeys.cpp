// The GeoTIFF 1.0 key table and the rendering of a LAS file's GeoKey VLRs
// (34735 directory, 34736 doubles, 34737 ascii) as "Name=value; ..." text.
#include <algorithm>
#include <string>

#include "cloud/las.hpp"
#include "cloud/las_layout.hpp"

namespace waymark::io {

namespace {

using namespace las_detail;

// Names of the GeoTIFF 1.0 keys (GeoTIFF spec section 6.2), so the rendered
// CRS text is readable without a key table at hand.
const char* geokey_name(std::uint16_t id) {
  switch (id) {
    case 1024:
      return "GTModelTypeGeoKey";
    case 1025:
      return "GTRasterTypeGeoKey";
    case 1026:
      return "GTCitationGeoKey";
    case 2048:
      return "GeographicTypeGeoKey";
    case 2049:
      return "GeogCitationGeoKey";
    case 2050:
      return "GeogGeodeticDatumGeoKey";
    case 2051:
      return "GeogPrimeMeridianGeoKey";
    case 2052:
      return "GeogLinearUnitsGeoKey";
    case 2053:
      return "GeogLinearUnitSizeGeoKey";
    case 2054:
      return "GeogAngularUnitsGeoKey";
    case 2055:
      return "GeogAngularUnitSizeGeoKey";
    case 2056:
      return "GeogEllipsoidGeoKey";
    case 2057:
      return "GeogSemiMajorAxisGeoKey";
    case 2058:
      return "GeogSemiMinorAxisGeoKey";
    case 2059:
      return "GeogInvFlatteningGeoKey";
    case 2060:
      return "GeogAzimuthUnitsGeoKey";
    case 2061:
      return "GeogPrimeMeridianLongGeoKey";
    case 3072:
      return "ProjectedCSTypeGeoKey";
    case 3073:
      return "PCSCitationGeoKey";
    case 3074:
      return "ProjectionGeoKey";
    case 3075:
      return "ProjCoordTransGeoKey";
    case 3076:
      return "ProjLinearUnitsGeoKey";
    case 3077:
      return "ProjLinearUnitSizeGeoKey";
    case 3078:
      return "ProjStdParallel1GeoKey";
    case 3079:
      return "ProjStdParallel2GeoKey";
    case 3080:
      return "ProjNatOriginLongGeoKey";
    case 3081:
      return "ProjNatOriginLatGeoKey";
    case 3082:
      return "ProjFalseEastingGeoKey";
    case 3083:
      return "ProjFalseNorthingGeoKey";
    case 3084:
      return "ProjFalseOriginLongGeoKey";
    case 3085:
      return "ProjFalseOriginLatGeoKey";
    case 3086:
      return "ProjFalseOriginEastingGeoKey";
    case 3087:
      return "ProjFalseOriginNorthingGeoKey";
    case 3088:
      return "ProjCenterLongGeoKey";
    case 3089:
      return "ProjCenterLatGeoKey";
    case 3090:
      return "ProjCenterEastingGeoKey";
    case 3091:
      return "ProjCenterNorthingGeoKey";
    case 3092:
      return "ProjScaleAtNatOriginGeoKey";
    case 3093:
      return "ProjScaleAtCenterGeoKey";
    case 3094:
      return "ProjAzimuthAngleGeoKey";
    case 3095:
      return "ProjStraightVertPoleLongGeoKey";
    case 4096:
      return "VerticalCSTypeGeoKey";
    case 4097:
      return "VerticalCitationGeoKey";
    case 4098:
      return "VerticalDatumGeoKey";
    case 4099:
      return "VerticalUnitsGeoKey";
    default:
      return nullptr;
  }
}

// The value of one key: inline short, doubles from 34736, or text from 34737
// (GeoTIFF ends each ascii value with '|'). Bad indices render as "?" rather
// than refusing the whole file over a metadata slip.
std::string geokey_value(std::uint16_t location, std::uint16_t count, std::uint16_t value,
                         const LasVlr* doubles, const LasVlr* ascii) {
  if (location == 0) return std::to_string(value);
  if (location == kGeoDoubleParamsId) {
    const std::size_t available = doubles ? doubles->payload.size() / sizeof(double) : 0;
    if (count == 0 || std::size_t{value} + count > available) return "?";
    std::string text;
    for (std::size_t k = 0; k < count; ++k) {
      if (k) text += ",";
      text += format_double(load<double>(doubles->payload.data() + (value + k) * sizeof(double)));
    }
    return text;
  }
  if (location == kGeoAsciiParamsId) {
    if (!ascii || std::size_t{value} + count > ascii->payload.size()) return "?";
    std::string text(ascii->payload.substr(value, count));
    while (!text.empty() && (text.back() == '|' || text.back() == '\0')) text.pop_back();
    return "\"" + text + "\"";
  }
  return "?";
}

}  // namespace

std::string describe_las_geokeys(const std::vector<LasVlr>& vlrs) {
  const LasVlr* directory = find_projection_vlr(vlrs, kGeoKeyDirectoryId);
  if (!directory) return "";
  const LasVlr* doubles = find_projection_vlr(vlrs, kGeoDoubleParamsId);
  const LasVlr* ascii = find_projection_vlr(vlrs, kGeoAsciiParamsId);
  // Directory: 4 shorts (version, revision, minor revision, key count), then
  // 4 shorts per key (id, location, count, value or index).
  const std::string_view data = directory->payload;
  const std::size_t shorts = data.size() / 2;
  if (shorts < 4) return "";
  const auto word = [&](std::size_t k) { return load<std::uint16_t>(data.data() + 2 * k); };
  const std::size_t keys = std::min<std::size_t>(word(3), (shorts - 4) / 4);
  std::string text;
  for (std::size_t k = 0; k < keys; ++k) {
    const std::size_t base = 4 + 4 * k;
    const std::uint16_t id = word(base);
    const char* name = geokey_name(id);
    if (!text.empty()) text += "; ";
    text += name ? name : "GeoKey";
    if (!name) text += std::to_string(id);
    text += '=';
    text += geokey_value(word(base + 1), word(base + 2), word(base + 3), doubles, ascii);
  }
  return text;
}

}  // namespace waymark::io
