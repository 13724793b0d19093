// Helper of laspy_peer_check.py: exposes our reader and writer to the Python side.
//
//   las_peer_tool dump FILE              every point as CSV (doubles in shortest exact form)
//   las_peer_tool copy IN OUT 3|6        read IN, write OUT as 1.2/3 or 1.4/6, same scale/offset
//   las_peer_tool synth OUT 3|6 N SEED   N synthetic points, automatic scale and offset
// Exit 1 with the las::Error message on a bad file.
#include "pointpillars_drone/las/las.hpp"

#include <charconv>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

namespace las = scatterconv::las;

namespace {

template <class T>
void put(std::string& s, T v) {
    char b[64];
    auto r = std::to_chars(b, b + sizeof b, v);
    s.append(b, r.ptr);
}

int dump(const std::string& path) {
    las::Reader r(path);
    std::fputs("X,Y,Z,x,y,z,intensity,return_number,number_of_returns,scan_direction_flag,"
               "edge_of_flight_line,classification,synthetic,key_point,withheld,overlap,"
               "scanner_channel,scan_angle_raw,scan_angle,user_data,point_source_id,gps_time,"
               "red,green,blue,nir\n",
               stdout);
    std::vector<las::Point> pts;
    std::string line;
    while (std::size_t n = r.read(pts, 8192)) {
        for (std::size_t i = 0; i < n; ++i) {
            const las::Point& p = pts[i];
            line.clear();
            auto field = [&](auto v) {
                put(line, v);
                line += ',';
            };
            field(p.X);
            field(p.Y);
            field(p.Z);
            field(p.x);
            field(p.y);
            field(p.z);
            field(unsigned(p.intensity));
            field(unsigned(p.return_number));
            field(unsigned(p.number_of_returns));
            field(unsigned(p.scan_direction_flag));
            field(unsigned(p.edge_of_flight_line));
            field(unsigned(p.classification));
            field(unsigned((p.classification_flags & las::kSynthetic) != 0));
            field(unsigned((p.classification_flags & las::kKeyPoint) != 0));
            field(unsigned((p.classification_flags & las::kWithheld) != 0));
            field(unsigned((p.classification_flags & las::kOverlap) != 0));
            field(unsigned(p.scanner_channel));
            field(int(p.scan_angle_raw));
            field(p.scan_angle);
            field(unsigned(p.user_data));
            field(unsigned(p.point_source_id));
            field(p.gps_time);
            field(unsigned(p.red));
            field(unsigned(p.green));
            field(unsigned(p.blue));
            put(line, unsigned(p.nir));
            line += '\n';
            std::fwrite(line.data(), 1, line.size(), stdout);
        }
    }
    return 0;
}

las::WriteFormat parse_format(const std::string& f) {
    if (f == "3") return las::WriteFormat::Las12Format3;
    if (f == "6") return las::WriteFormat::Las14Format6;
    std::fprintf(stderr, "las_peer_tool: format must be 3 or 6, not %s\n", f.c_str());
    std::exit(2);
}

int copy(const std::string& in, const std::string& out, las::WriteFormat f) {
    las::Reader r(in);
    const las::Header& h = r.header();
    las::WriterOptions o;
    o.format = f;
    o.scale = h.scale;
    o.offset = h.offset;
    o.system_identifier = h.system_identifier;
    o.creation_day = h.creation_day ? h.creation_day : 1;
    o.creation_year = h.creation_year ? h.creation_year : 2024;
    o.file_source_id = h.file_source_id;
    o.guid = h.guid;
    las::Writer w(out, o);
    std::vector<las::Point> pts;
    while (r.read(pts, 8192)) w.write(pts);
    w.close();
    return 0;
}

int synth(const std::string& out, las::WriteFormat f, std::size_t n, unsigned seed) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> ux(0, 80.64), uy(-40.32, 40.32), uz(-10.5, 10.5);
    const bool v14 = f == las::WriteFormat::Las14Format6;
    std::vector<las::Point> pts(n);
    for (std::size_t i = 0; i < n; ++i) {
        las::Point& p = pts[i];
        p.x = ux(rng);
        p.y = uy(rng);
        p.z = uz(rng);
        p.gps_time = 1.7e9 + double(i) * 1e-5;
        p.intensity = std::uint16_t(rng());
        p.number_of_returns = std::uint8_t(1 + rng() % (v14 ? 15 : 7));
        p.return_number = std::uint8_t(1 + rng() % p.number_of_returns);
        p.classification = std::uint8_t(rng() % (v14 ? 256 : 32));
        p.classification_flags = std::uint8_t(rng() % (v14 ? 16 : 8));
        p.scanner_channel = v14 ? std::uint8_t(rng() % 4) : 0;
        p.scan_direction_flag = std::uint8_t(rng() % 2);
        p.edge_of_flight_line = std::uint8_t(rng() % 2);
        p.scan_angle = v14 ? float(int(rng() % 30001) - 15000) * 0.006f : float(int(rng() % 181) - 90);
        p.user_data = std::uint8_t(rng());
        p.point_source_id = std::uint16_t(rng());
        p.red = std::uint16_t(rng());
        p.green = std::uint16_t(rng());
        p.blue = std::uint16_t(rng());
    }
    las::WriterOptions o;
    o.format = f;
    o.creation_day = 42;
    o.creation_year = 2025;
    o.global_encoding = std::uint16_t(v14 ? 0x11 : 0x1);  // adjusted standard GPS time
    las::write_file(out, pts, o);
    return 0;
}

}  // namespace

int main(int argc, char** argv) {
    const std::vector<std::string> a(argv + 1, argv + argc);
    try {
        if (a.size() == 2 && a[0] == "dump") return dump(a[1]);
        if (a.size() == 4 && a[0] == "copy") return copy(a[1], a[2], parse_format(a[3]));
        if (a.size() == 5 && a[0] == "synth")
            return synth(a[1], parse_format(a[2]), std::strtoull(a[3].c_str(), nullptr, 10),
                         unsigned(std::strtoul(a[4].c_str(), nullptr, 10)));
    } catch (const las::Error& e) {
        std::fprintf(stderr, "las_peer_tool: %s\n", e.what());
        return 1;
    }
    std::fputs("usage: las_peer_tool dump FILE | copy IN OUT 3|6 | synth OUT 3|6 N SEED\n", stderr);
    return 2;
}
