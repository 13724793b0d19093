// las-info [--json] FILE: the header, the VLRs and per-field statistics of a LAS file, in the
// spirit of `pdal info --summary`. Exit status 0 on success, 1 when the file cannot be read
// (the reader's message goes to stderr), 2 on bad usage.
#include "pointpillars_drone/las/las.hpp"

#include <nlohmann/json.hpp>

#include <charconv>
#include <cstdio>
#include <cstring>
#include <iostream>
#include <string>

namespace las = scatterconv::las;
using nlohmann::json;

namespace {

const char* kUsage =
    "usage: las-info [--json] FILE\n"
    "Prints the header, the VLRs and the min/max of every field of a LAS file (1.0-1.4,\n"
    "point formats 0-10, uncompressed), with class and return counts.\n"
    "  --json   print one JSON document instead of text\n"
    "  --help   print this help\n";

// Shortest text that reads back as the same double.
std::string d2s(double v) {
    char b[64];
    auto r = std::to_chars(b, b + sizeof b, v);
    return std::string(b, r.ptr);
}

template <class A>
std::string join(const A& a, std::size_t n) {
    std::string s;
    for (std::size_t i = 0; i < n; ++i) {
        if (i) s += ' ';
        if constexpr (std::is_floating_point_v<typename A::value_type>)
            s += d2s(a[i]);
        else
            s += std::to_string(a[i]);
    }
    return s;
}

// (name, min, max) of every field the format carries, in a fixed order.
struct Row {
    std::string name;
    json min, max;
};

std::vector<Row> rows(const las::Summary& s, std::uint8_t fields) {
    std::vector<Row> r = {
        {"X", s.X.min, s.X.max},
        {"Y", s.Y.min, s.Y.max},
        {"Z", s.Z.min, s.Z.max},
        {"x", s.x.min, s.x.max},
        {"y", s.y.min, s.y.max},
        {"z", s.z.min, s.z.max},
        {"intensity", s.intensity.min, s.intensity.max},
        {"return_number", s.return_number.min, s.return_number.max},
        {"number_of_returns", s.number_of_returns.min, s.number_of_returns.max},
        {"scan_direction_flag", s.scan_direction_flag.min, s.scan_direction_flag.max},
        {"edge_of_flight_line", s.edge_of_flight_line.min, s.edge_of_flight_line.max},
        {"classification", s.classification.min, s.classification.max},
        {"scan_angle_raw", s.scan_angle_raw.min, s.scan_angle_raw.max},
        {"scan_angle", s.scan_angle.min, s.scan_angle.max},
        {"user_data", s.user_data.min, s.user_data.max},
        {"point_source_id", s.point_source_id.min, s.point_source_id.max},
    };
    if (fields & las::kExtended)
        r.push_back({"scanner_channel", s.scanner_channel.min, s.scanner_channel.max});
    if (fields & las::kHasGpsTime) r.push_back({"gps_time", s.gps_time.min, s.gps_time.max});
    if (fields & las::kHasRgb) {
        r.push_back({"red", s.red.min, s.red.max});
        r.push_back({"green", s.green.min, s.green.max});
        r.push_back({"blue", s.blue.min, s.blue.max});
    }
    if (fields & las::kHasNir) r.push_back({"nir", s.nir.min, s.nir.max});
    return r;
}

json vlr_json(const las::Vlr& v) {
    return {{"user_id", v.user_id},           {"record_id", v.record_id},
            {"record_length", v.record_length}, {"description", v.description},
            {"header_offset", v.header_offset}, {"data_offset", v.data_offset}};
}

json to_json(const std::string& file, const las::Reader& r, const las::Summary& s) {
    const las::Header& h = r.header();
    json hj = {
        {"version", std::to_string(h.version_major) + "." + std::to_string(h.version_minor)},
        {"version_major", h.version_major},
        {"version_minor", h.version_minor},
        {"file_source_id", h.file_source_id},
        {"global_encoding", h.global_encoding},
        {"project_id", las::guid_string(h.guid)},
        {"system_identifier", h.system_identifier},
        {"generating_software", h.generating_software},
        {"creation_day", h.creation_day},
        {"creation_year", h.creation_year},
        {"header_size", h.header_size},
        {"offset_to_point_data", h.offset_to_point_data},
        {"number_of_vlrs", h.number_of_vlrs},
        {"point_format", h.point_format},
        {"point_record_length", h.point_record_length},
        {"extra_bytes_per_record", h.extra_bytes_per_record()},
        {"legacy_point_count", h.legacy_point_count},
        {"legacy_points_by_return", h.legacy_points_by_return},
        {"point_count", h.point_count},
        {"points_by_return", h.points_by_return},
        {"scale", h.scale},
        {"offset", h.offset},
        {"min", h.min},
        {"max", h.max},
        {"start_of_waveform_data", h.start_of_waveform_data},
        {"start_of_first_evlr", h.start_of_first_evlr},
        {"number_of_evlrs", h.number_of_evlrs},
        {"point_data_end", h.point_data_end()},
    };
    json vlrs = json::array(), evlrs = json::array();
    for (const auto& v : h.vlrs) vlrs.push_back(vlr_json(v));
    for (const auto& v : h.evlrs) evlrs.push_back(vlr_json(v));

    json dims = json::object();
    if (s.count)
        for (const Row& row : rows(s, las::point_format_info(h.point_format)->fields))
            dims[row.name] = {{"min", row.min}, {"max", row.max}};
    json classes = json::object(), returns = json::object();
    for (int c = 0; c < 256; ++c)
        if (s.class_counts[c]) classes[std::to_string(c)] = s.class_counts[c];
    for (int i = 0; i < 16; ++i)
        if (s.return_counts[i]) returns[std::to_string(i)] = s.return_counts[i];
    json summary = {
        {"num_points", s.count},
        {"dimensions", dims},
        {"classification_counts", classes},
        {"return_number_counts", returns},
        {"flags",
         {{"synthetic", s.synthetic}, {"key_point", s.key_point}, {"withheld", s.withheld},
          {"overlap", s.overlap}}},
    };
    if (s.count)
        summary["bounds"] = {{"minx", s.x.min}, {"maxx", s.x.max}, {"miny", s.y.min},
                             {"maxy", s.y.max}, {"minz", s.z.min}, {"maxz", s.z.max}};
    return {{"filename", file},         {"file_size", r.file_size()},
            {"trailing_bytes", r.trailing_bytes()}, {"header", hj},
            {"vlrs", vlrs},             {"evlrs", evlrs},
            {"summary", summary}};
}

void print_text(const std::string& file, const las::Reader& r, const las::Summary& s) {
    const las::Header& h = r.header();
    std::printf("%s\n", file.c_str());
    std::printf("  LAS %u.%u, point format %u, %u-byte records (%u extra bytes), %llu points\n",
                h.version_major, h.version_minor, h.point_format, h.point_record_length,
                h.extra_bytes_per_record(), static_cast<unsigned long long>(h.point_count));
    std::printf("  system identifier    \"%s\"\n", h.system_identifier.c_str());
    std::printf("  generating software  \"%s\"\n", h.generating_software.c_str());
    std::printf("  creation date        day %u of %u\n", h.creation_day, h.creation_year);
    std::printf("  file source id       %u\n", h.file_source_id);
    std::printf("  global encoding      0x%04x\n", h.global_encoding);
    std::printf("  project id           %s\n", las::guid_string(h.guid).c_str());
    std::printf("  header size          %u\n", h.header_size);
    std::printf("  offset to points     %u (points end at byte %llu; file %llu bytes, %llu trailing)\n",
                h.offset_to_point_data, static_cast<unsigned long long>(h.point_data_end()),
                static_cast<unsigned long long>(r.file_size()),
                static_cast<unsigned long long>(r.trailing_bytes()));
    std::printf("  scale                %s\n", join(h.scale, 3).c_str());
    std::printf("  offset               %s\n", join(h.offset, 3).c_str());
    std::printf("  header min           %s\n", join(h.min, 3).c_str());
    std::printf("  header max           %s\n", join(h.max, 3).c_str());
    std::printf("  points by return     %s\n",
                join(h.points_by_return, h.version_minor >= 4 ? 15 : 5).c_str());
    if (h.version_minor >= 3)
        std::printf("  waveform data start  %llu\n",
                    static_cast<unsigned long long>(h.start_of_waveform_data));
    if (h.version_minor >= 4)
        std::printf("  EVLRs                %u from byte %llu\n", h.number_of_evlrs,
                    static_cast<unsigned long long>(h.start_of_first_evlr));
    std::printf("  VLRs                 %u\n", h.number_of_vlrs);
    auto list = [](const std::vector<las::Vlr>& v) {
        for (const auto& x : v)
            std::printf("    %-16s %5u  %6llu bytes at %llu  \"%s\"\n", x.user_id.c_str(),
                        x.record_id, static_cast<unsigned long long>(x.record_length),
                        static_cast<unsigned long long>(x.data_offset), x.description.c_str());
    };
    list(h.vlrs);
    if (!h.evlrs.empty()) {
        std::printf("  EVLR list\n");
        list(h.evlrs);
    }
    std::printf("summary: %llu points\n", static_cast<unsigned long long>(s.count));
    if (s.count == 0) return;
    std::printf("  %-20s %22s %22s\n", "dimension", "min", "max");
    for (const Row& row : rows(s, las::point_format_info(h.point_format)->fields)) {
        auto show = [](const json& v) {
            return v.is_number_float() ? d2s(v.get<double>()) : v.dump();
        };
        std::printf("  %-20s %22s %22s\n", row.name.c_str(), show(row.min).c_str(),
                    show(row.max).c_str());
    }
    std::printf("  classification counts\n");
    for (int c = 0; c < 256; ++c)
        if (s.class_counts[c])
            std::printf("    %3d %llu\n", c, static_cast<unsigned long long>(s.class_counts[c]));
    std::printf("  return number counts\n");
    for (int i = 0; i < 16; ++i)
        if (s.return_counts[i])
            std::printf("    %3d %llu\n", i, static_cast<unsigned long long>(s.return_counts[i]));
    std::printf("  flags: synthetic %llu, key-point %llu, withheld %llu, overlap %llu\n",
                static_cast<unsigned long long>(s.synthetic),
                static_cast<unsigned long long>(s.key_point),
                static_cast<unsigned long long>(s.withheld),
                static_cast<unsigned long long>(s.overlap));
}

}  // namespace

int main(int argc, char** argv) {
    bool as_json = false;
    std::string file;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "--help" || a == "-h") {
            std::fputs(kUsage, stdout);
            return 0;
        }
        if (a == "--json") {
            as_json = true;
        } else if (a.size() > 1 && a[0] == '-') {
            std::fprintf(stderr, "las-info: unknown option %s\n%s", a.c_str(), kUsage);
            return 2;
        } else if (file.empty()) {
            file = a;
        } else {
            std::fprintf(stderr, "las-info: one FILE only\n%s", kUsage);
            return 2;
        }
    }
    if (file.empty()) {
        std::fputs(kUsage, stderr);
        return 2;
    }
    try {
        las::Reader reader(file);
        const las::Summary s = las::summarize(reader);
        if (as_json) {
            // Text fields are raw bytes from the file: replace invalid UTF-8 rather than throw.
            std::cout << to_json(file, reader, s).dump(2, ' ', false,
                                                       json::error_handler_t::replace)
                      << '\n';
        } else {
            print_text(file, reader, s);
        }
    } catch (const las::Error& e) {
        std::fprintf(stderr, "las-info: %s\n", e.what());
        return 1;
    } catch (const std::exception& e) {
        std::fprintf(stderr, "las-info: %s: %s\n", file.c_str(), e.what());
        return 1;
    }
    return 0;
}
