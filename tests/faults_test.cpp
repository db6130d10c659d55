// Hostile input and faults against the built programs and the libraries
// behind them: outputs that must not be replaced, interrupted runs, a full
// disk, out-of-range numbers on the command line and in files.
// Each test names the promise of the docs it holds the program to.
#include <gtest/gtest.h>

#include <csignal>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>
#include <string>
#include <thread>
#include <vector>

#include <fcntl.h>
#include <spawn.h>
#include <sys/file.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <opencv2/imgcodecs.hpp>

#include "builder/tile_writer.h"
#include "common/dataset_io.h"
#include "common/random.h"
#include "common/tile_format.h"
#include "common/tile_reader.h"
#include "runtime/output_file.h"
#include "common/yaml_text.h"
#include "runtime/poses_sink.h"
#include "runtime/profile.h"
#include "tests/test_util.h"

extern char** environ;

namespace mavloc {
namespace {

namespace fs = std::filesystem;
using testing::ReadText;
using testing::ScratchDir;
using testing::WriteText;

const std::string kLocalize = std::string(MAVLOC_BIN_DIR) + "/mavloc-localize";

// A small tile (two cutouts of random features) and a flight folder of
// `frames` rows that all show the same noise image: enough for the program
// to run frame after frame (no fixes; every row says why).
struct RunFiles {
  std::string tile, flight;
};

RunFiles MakeRun(const ScratchDir& dir, int frames) {
  TileContent c;
  c.origin = Vec3(683000.0, 247000.0, 400.0);
  c.descriptor_type = fb::DescriptorType::OrbBinary;
  c.descriptor_bytes = 64;
  uint64_t rng = 20;
  for (int k = 0; k < 2; ++k) {
    TileContentPanorama pano;
    pano.id = "pano" + std::to_string(k);
    pano.world_from_pano.position = c.origin + Vec3(20.0 * k, 0, 2.5);
    pano.geotag_world_from_pano = pano.world_from_pano;
    c.panoramas.push_back(pano);
    TileContentCutout cut;
    cut.id = pano.id + "_y000_p00";
    cut.panorama = static_cast<uint32_t>(k);
    cut.hfov_deg = 90;
    cut.width = 640;
    cut.height = 360;
    cut.fx = cut.fy = 320;
    cut.cx = 319.5;
    cut.cy = 179.5;
    cut.world_from_cam.position = pano.world_from_pano.position;
    if (k == 1) cut.kind = fb::CutoutKind::AirView;  // a kind field present in the file
    cut.feature_begin = static_cast<uint32_t>(c.keypoints.size());
    cut.feature_count = 40;
    for (int i = 0; i < 40; ++i) {
      TileKeypoint kp;
      kp.x = static_cast<float>(RandomUniform(rng, 0, 639));
      kp.y = static_cast<float>(RandomUniform(rng, 0, 359));
      kp.size = 31;
      kp.response = 1;
      c.keypoints.push_back(kp);
      for (int b = 0; b < 64; ++b) c.descriptors.push_back(static_cast<uint8_t>(RandomU64(rng)));
      c.points3d.push_back(TilePoint3f{static_cast<float>(20.0 * k + RandomUniform(rng, -5, 5)), 15.0f,
                                       static_cast<float>(RandomUniform(rng, 0, 10))});
    }
    c.cutouts.push_back(cut);
  }
  RunFiles run;
  run.tile = dir.File("tile.mavdb");
  WriteTile(run.tile, c);
  run.flight = dir.File("flight");
  fs::create_directories(fs::path(run.flight) / "images");
  CameraInfo camera;
  camera.camera = PinholeCamera::Centred(640, 360, 80);
  WriteCameraYaml(run.flight + "/camera.yaml", camera);
  cv::Mat image(360, 640, CV_8UC1);
  cv::randu(image, 0, 255);
  cv::imwrite(run.flight + "/images/f.png", image);
  std::vector<FrameRecord> rows;
  for (int i = 0; i < frames; ++i) {
    FrameRecord r;
    r.frame_id = i;
    r.t_s = 0.1 * i;
    r.image = "f.png";
    rows.push_back(r);
  }
  WriteFrames(run.flight + "/frames.csv", rows);
  return run;
}

struct Outcome {
  int exit_code = -1;  // -1 when ended by a signal
  int signal = 0;
  std::string log;     // stderr
  std::string out;     // stdout
};

// Runs a shell command line with stdout and stderr captured.
Outcome Shell(const ScratchDir& dir, const std::string& command) {
  const std::string out = dir.File("stdout.txt"), err = dir.File("stderr.txt");
  const int rc = std::system((command + " > " + out + " 2> " + err).c_str());
  Outcome o;
  if (WIFEXITED(rc)) o.exit_code = WEXITSTATUS(rc);
  o.log = ReadText(err);
  o.out = ReadText(out);
  return o;
}

std::string LocalizeCommand(const RunFiles& run, const std::string& out, const std::string& extra = "") {
  return kLocalize + " --db " + run.tile + " --flight " + run.flight + " --out " + out + " --threads 1 " + extra;
}

std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> lines;
  size_t from = 0;
  for (size_t to; (to = text.find('\n', from)) != std::string::npos; from = to + 1)
    lines.push_back(text.substr(from, to - from));
  if (from < text.size()) lines.push_back(text.substr(from));
  return lines;
}

// Files in the folder whose name contains ".tmp-".
std::vector<std::string> TempFiles(const fs::path& folder) {
  std::vector<std::string> names;
  for (const auto& e : fs::directory_iterator(folder))
    if (e.path().filename().string().find(".tmp-") != std::string::npos) names.push_back(e.path().string());
  return names;
}

#define SKIP_WITHOUT(program) \
  if (!fs::exists(program)) GTEST_SKIP() << program << " not built"

// ---- --out: what may be replaced -----------------------------------------------------------

// An output that is not a regular file, or that is one of the run's inputs,
// is refused at start with exit status 1 and a message naming it; it is left
// as it was.
TEST(FaultsOutput, NonRegularFilesAndInputsAreRefusedAtStartAndLeftAlone) {
  SKIP_WITHOUT(kLocalize);
  ScratchDir dir("out_refused");
  const RunFiles run = MakeRun(dir, 3);
  ASSERT_EQ(mkfifo(dir.File("fifo").c_str(), 0600), 0);
  fs::create_symlink(dir.File("fifo"), dir.File("link_to_fifo"));
  fs::create_symlink(dir.File("absent"), dir.File("dangling"));
  fs::create_directories(dir.File("folder"));
  fs::create_hard_link(run.tile, dir.File("tile_link.mavdb"));
  const std::string tile_bytes = ReadText(run.tile);
  struct Case {
    std::string out, needle;
  } cases[] = {
      {dir.File("folder"), "is a directory"},
      {dir.File("fifo"), "is a FIFO"},
      {dir.File("link_to_fifo"), "is a FIFO"},
      {dir.File("dangling"), "dangling symbolic link"},
      {dir.File("no/such/folder/poses.csv"), "does not exist"},
      {run.tile, "is the tile (--db)"},
      {dir.File("tile_link.mavdb"), "is the tile (--db)"},
      {run.flight + "/frames.csv", "is the flight's frames.csv"},
      {run.flight + "/camera.yaml", "is the flight's camera.yaml"},
      {run.flight + "/images/f.png", "is an image of the flight"},
  };
  for (const Case& c : cases) {
    const Outcome o = Shell(dir, LocalizeCommand(run, c.out));
    EXPECT_EQ(o.exit_code, 1) << c.out << "\n" << o.log;
    EXPECT_NE(o.log.find(c.out), std::string::npos) << o.log;
    EXPECT_NE(o.log.find(c.needle), std::string::npos) << c.needle << " in\n" << o.log;
    EXPECT_EQ(Lines(o.log).size(), 1u) << "one clear message:\n" << o.log;
  }
  // --camera and --profile files are inputs too.
  WriteText(dir.File("profile.yaml"), "threads: 1\n");
  const Outcome p = Shell(dir, LocalizeCommand(run, dir.File("profile.yaml"), "--profile " + dir.File("profile.yaml")));
  EXPECT_EQ(p.exit_code, 1);
  EXPECT_NE(p.log.find("is the profile (--profile)"), std::string::npos) << p.log;
  const Outcome k = Shell(dir, LocalizeCommand(run, dir.File("cam.yaml"), "--camera " + run.flight + "/camera.yaml"));
  EXPECT_EQ(k.exit_code, 0) << k.log;  // a new file beside the inputs is fine
  const Outcome k2 = Shell(dir, LocalizeCommand(run, run.flight + "/camera.yaml", "--camera " + run.flight + "/camera.yaml"));
  EXPECT_EQ(k2.exit_code, 1) << k2.log;
  EXPECT_NE(k2.log.find("is the camera (--camera)"), std::string::npos) << k2.log;

  // Left as they were: the FIFO and the links are still what they were, the tile is intact.
  EXPECT_TRUE(fs::is_fifo(fs::symlink_status(dir.File("fifo"))));
  EXPECT_TRUE(fs::is_symlink(fs::symlink_status(dir.File("link_to_fifo"))));
  EXPECT_TRUE(fs::is_symlink(fs::symlink_status(dir.File("dangling"))));
  EXPECT_TRUE(ReadText(run.tile) == tile_bytes) << "the tile was changed";
  EXPECT_TRUE(TempFiles(dir.path()).empty());
}

// A symbolic link to a regular file is written through: the link stays.
TEST(FaultsOutput, ALinkToARegularFileIsWrittenThrough) {
  SKIP_WITHOUT(kLocalize);
  ScratchDir dir("out_link");
  const RunFiles run = MakeRun(dir, 3);
  fs::create_directories(dir.File("logs"));
  WriteText(dir.File("logs/poses.csv"), "old\n");
  fs::create_symlink(dir.File("logs/poses.csv"), dir.File("poses.csv"));
  const Outcome o = Shell(dir, LocalizeCommand(run, dir.File("poses.csv")));
  ASSERT_EQ(o.exit_code, 0) << o.log;
  EXPECT_TRUE(fs::is_symlink(fs::symlink_status(dir.File("poses.csv"))));
  EXPECT_EQ(ReadPoses(dir.File("logs/poses.csv")).size(), 3u);
  EXPECT_TRUE(TempFiles(dir.path()).empty());
  EXPECT_TRUE(TempFiles(dir.path() / "logs").empty());
}

// --out - writes the table to standard output (the timing table then goes
// to stderr), nothing to the folder.
TEST(FaultsOutput, DashIsStandardOutput) {
  SKIP_WITHOUT(kLocalize);
  ScratchDir dir("out_stdout");
  const RunFiles run = MakeRun(dir, 4);
  const Outcome o = Shell(dir, LocalizeCommand(run, "-"));
  ASSERT_EQ(o.exit_code, 0) << o.log;
  const std::vector<std::string> lines = Lines(o.out);
  ASSERT_EQ(lines.size(), 5u) << o.out;
  EXPECT_EQ(lines[0], PosesHeader());
  EXPECT_EQ(lines[1].rfind("0,", 0), 0u) << lines[1];
  EXPECT_EQ(lines[4].rfind("3,", 0), 0u) << lines[4];
  EXPECT_NE(o.log.find("wrote standard output (4 rows)"), std::string::npos) << o.log;
  EXPECT_NE(o.log.find("capture"), std::string::npos) << "the timing table on stderr:\n" << o.log;
  EXPECT_FALSE(fs::exists(dir.File("-")));
}

// ---- rows as the run goes; interrupted runs ------------------------------------------------

// Each row is in the temp file as soon as Write returns (a power cut keeps
// it); Close renames it into place.
TEST(FaultsOutput, RowsAreInTheFileAsTheRunGoes) {
  ScratchDir dir("out_rows");
  const std::string out = dir.File("poses.csv");
  PosesSink sink(out);
  const std::string tmp = TempOutputPath(out);
  for (int i = 0; i < 3; ++i) {
    PoseRecord r;
    r.frame_id = i;
    r.status = PoseStatus::kNoMatch;
    ASSERT_TRUE(sink.Write(r));
    const std::vector<std::string> lines = Lines(ReadText(tmp));
    ASSERT_EQ(lines.size(), static_cast<size_t>(i + 2));
    EXPECT_EQ(lines.back().rfind(std::to_string(i) + ",", 0), 0u);
  }
  EXPECT_FALSE(fs::exists(out));
  sink.Close();
  EXPECT_EQ(ReadPoses(out).size(), 3u);
  EXPECT_TRUE(TempFiles(dir.path()).empty());
}

// Starts a shell command line that execs the program (so the pid is the program's).
pid_t Spawn(const std::string& command) {
  pid_t pid = 0;
  const std::string exec_command = "exec " + command;
  const char* argv[] = {"/bin/sh", "-c", exec_command.c_str(), nullptr};
  if (posix_spawn(&pid, "/bin/sh", nullptr, nullptr, const_cast<char**>(argv), environ) != 0) return -1;
  return pid;
}

// Waits until the file has at least `lines` lines (or 60 s).
bool WaitForLines(const std::string& path, size_t lines) {
  for (int i = 0; i < 6000; ++i) {
    if (fs::exists(path) && Lines(ReadText(path)).size() >= lines) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return false;
}

// SIGINT, SIGTERM, SIGHUP: the rows so far are finished into poses.csv (no
// temp file left) and the program ends by that signal.
TEST(FaultsOutput, SignalsFinishTheOutputWithTheRowsSoFar) {
  SKIP_WITHOUT(kLocalize);
  ScratchDir dir("out_signal");
  const RunFiles run = MakeRun(dir, 3000);
  for (const int number : {SIGINT, SIGTERM, SIGHUP}) {
    for (const int threads : {1, 2}) {
      SCOPED_TRACE(std::string(strsignal(number)) + ", threads " + std::to_string(threads));
      const std::string out = dir.File("poses.csv");
      fs::remove(out);
      const pid_t pid = Spawn(LocalizeCommand(run, out, "--threads " + std::to_string(threads)) + " 2> " +
                              dir.File("log.txt") + " > /dev/null");
      ASSERT_GT(pid, 0);
      ASSERT_TRUE(WaitForLines(out + ".tmp-" + std::to_string(pid), 4)) << ReadText(dir.File("log.txt"));
      ASSERT_EQ(::kill(pid, number), 0);
      int status = 0;
      ASSERT_EQ(::waitpid(pid, &status, 0), pid);
      EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == number) << status << ReadText(dir.File("log.txt"));
      const std::vector<PoseRecord> rows = ReadPoses(out);
      EXPECT_GE(rows.size(), 3u);
      EXPECT_LT(rows.size(), 3000u);
      for (size_t i = 0; i < rows.size(); ++i) EXPECT_EQ(rows[i].frame_id, static_cast<long long>(i));
      EXPECT_TRUE(TempFiles(dir.path()).empty());
      EXPECT_NE(ReadText(dir.File("log.txt")).find("ended by signal"), std::string::npos);
    }
  }
}

// A run killed outright (SIGKILL: no clean end) leaves its temp file with
// its complete rows; the next run with the same --out finishes it into
// place before it starts, even if it then refuses to run.
TEST(FaultsOutput, TheNextRunFinishesAKilledRunsRows) {
  SKIP_WITHOUT(kLocalize);
  ScratchDir dir("out_killed");
  const RunFiles run = MakeRun(dir, 3000);
  const std::string out = dir.File("poses.csv");
  const pid_t pid = Spawn(LocalizeCommand(run, out) + " 2> /dev/null > /dev/null");
  ASSERT_GT(pid, 0);
  const std::string tmp = out + ".tmp-" + std::to_string(pid);
  ASSERT_TRUE(WaitForLines(tmp, 4));
  ASSERT_EQ(::kill(pid, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(::waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(fs::exists(tmp));
  const size_t rows_done = Lines(ReadText(tmp)).size() - 1;
  // An older dead run's file, and half a row at the end of the killed one's.
  WriteText(out + ".tmp-1", PosesHeader() + "\n");
  fs::last_write_time(out + ".tmp-1", fs::last_write_time(tmp) - std::chrono::hours(1));
  { std::ofstream(tmp, std::ios::app) << "123,4.5,o"; }
  // The next run is refused (no such tile), but first it finishes the dead one's rows.
  const Outcome o = Shell(dir, kLocalize + " --db " + dir.File("absent.mavdb") + " --flight " + run.flight +
                                    " --out " + out);
  EXPECT_EQ(o.exit_code, 2) << o.log;
  EXPECT_NE(o.log.find("finished the " + std::to_string(rows_done) + " rows of an interrupted run"), std::string::npos)
      << o.log;
  const std::vector<PoseRecord> rows = ReadPoses(out);
  EXPECT_EQ(rows.size(), rows_done);
  EXPECT_TRUE(TempFiles(dir.path()).empty());
}

// A temp file whose run is alive (it holds the lock) is left alone.
TEST(FaultsOutput, ALiveRunsTempFileIsLeftAlone) {
  ScratchDir dir("out_live");
  const std::string out = dir.File("poses.csv");
  const std::string other = out + ".tmp-77";
  WriteText(other, PosesHeader() + "\n1,0.1,no_match\n");
  const int fd = ::open(other.c_str(), O_RDWR);
  ASSERT_EQ(::flock(fd, LOCK_EX | LOCK_NB), 0);
  const DeadRunOutput d = FinishDeadRunsOutput(out);
  EXPECT_TRUE(d.finished_from.empty());
  EXPECT_EQ(d.removed, 0);
  EXPECT_TRUE(fs::exists(other));
  EXPECT_FALSE(fs::exists(out));
  ::close(fd);  // the run "dies"
  const DeadRunOutput after = FinishDeadRunsOutput(out);
  EXPECT_EQ(after.finished_from, other);
  EXPECT_EQ(after.finished_rows, 1);
  EXPECT_FALSE(fs::exists(other));
  EXPECT_EQ(ReadText(out), PosesHeader() + "\n1,0.1,no_match\n");
}

// ---- a full disk ------------------------------------------------------------------------

// A failed write (here a file size limit, EFBIG, as a full disk gives
// ENOSPC) is found at that row: the rows before it stay, nothing after it
// is written, Close puts them in place and throws.
TEST(FaultsOutput, AFailedWriteIsFoundAtOnceAndTheRowsBeforeItStay) {
  ScratchDir dir("out_full_sink");
  const std::string out = dir.File("poses.csv");
  rlimit old;
  ASSERT_EQ(getrlimit(RLIMIT_FSIZE, &old), 0);
  const auto old_handler = std::signal(SIGXFSZ, SIG_IGN);
  PosesSink sink(out);
  rlimit small = old;
  small.rlim_cur = 2000;
  ASSERT_EQ(setrlimit(RLIMIT_FSIZE, &small), 0);
  int first_failure = -1;
  for (int i = 0; i < 100; ++i) {
    PoseRecord r;
    r.frame_id = i;
    r.status = PoseStatus::kNoMatch;
    if (!sink.Write(r)) {
      first_failure = i;
      break;
    }
  }
  setrlimit(RLIMIT_FSIZE, &old);
  std::signal(SIGXFSZ, old_handler);
  ASSERT_GT(first_failure, 0);
  EXPECT_TRUE(sink.failed());
  EXPECT_EQ(sink.rows(), static_cast<size_t>(first_failure));
  PoseRecord later;
  EXPECT_FALSE(sink.Write(later)) << "nothing is written after a failed write";
  try {
    sink.Close();
    ADD_FAILURE() << "Close after a failed write must throw";
  } catch (const OutputError& e) {
    EXPECT_NE(std::string(e.what()).find("write failed after " + std::to_string(first_failure) + " rows"),
              std::string::npos)
        << e.what();
  }
  const std::string text = ReadText(out);
  EXPECT_EQ(text.back(), '\n') << "no half row";
  EXPECT_EQ(ReadPoses(out).size(), static_cast<size_t>(first_failure));
  EXPECT_TRUE(TempFiles(dir.path()).empty());
}

// The program stops at the first failed write with a message naming the
// file and exits 1; poses.csv holds the rows before it.
TEST(FaultsOutput, TheProgramStopsAtTheFirstFailedWrite) {
  SKIP_WITHOUT(kLocalize);
  ScratchDir dir("out_full");
  const RunFiles run = MakeRun(dir, 200);
  const std::string out = dir.File("poses.csv");
  // ulimit -f counts 1024-byte blocks: room for the header and a few rows.
  const Outcome o = Shell(dir, "ulimit -f 2; " + LocalizeCommand(run, out));
  EXPECT_EQ(o.exit_code, 1) << o.log;
  EXPECT_NE(o.log.find(out + ": write failed at frame"), std::string::npos) << o.log;
  EXPECT_NE(o.log.find("File too large"), std::string::npos) << o.log;
  const std::vector<PoseRecord> rows = ReadPoses(out);
  EXPECT_GT(rows.size(), 0u);
  EXPECT_LT(rows.size(), 50u);
  EXPECT_NE(o.log.find(std::to_string(rows.size() + 1) + " frames in"), std::string::npos)
      << "the run ends at the failed row:\n" << o.log;
  EXPECT_TRUE(TempFiles(dir.path()).empty());
}

// ---- command-line numbers ------------------------------------------------------------------

// Every numeric option is a whole number of its type inside the profile
// field's range (or the option's own); anything else is refused before the
// run with the option named, exit 2, and nothing written.
TEST(FaultsArguments, OutOfRangeAndIllFormedNumbersAreRefused) {
  SKIP_WITHOUT(kLocalize);
  ScratchDir dir("args");
  const RunFiles run = MakeRun(dir, 2);
  const std::string out = dir.File("poses.csv");
  const std::vector<std::pair<std::string, std::string>> refused = {
      {"--threads nan", "--threads"},       {"--threads 1e20", "--threads"},   {"--threads 3", "threads must be in [1, 2]"},
      {"--threads 1.5", "--threads"},       {"--threads ''", "--threads"},     {"--seed -1", "--seed"},
      {"--seed 1e3", "--seed"},             {"--seed 99999999999999999999", "--seed"},
      {"--budget-ms nan", "--budget-ms"},   {"--budget-ms -5", "budget_ms must be >= 0"},
      {"--budget-ms inf", "--budget-ms"},   {"--budget-ms 5ms", "--budget-ms"},
      {"--max-frames -3", "--max-frames"},  {"--max-frames 0", "--max-frames"},
      {"--max-frames 2.5", "--max-frames"}, {"--mavlink-sysid 300", "--mavlink-sysid"},
      {"--mavlink-compid -1", "--mavlink-compid"},
  };
  for (const auto& [args, needle] : refused) {
    const Outcome o = Shell(dir, LocalizeCommand(run, out) + " " + args);
    EXPECT_EQ(o.exit_code, 2) << args << "\n" << o.log;
    EXPECT_NE(o.log.find(needle), std::string::npos) << args << ": " << o.log;
    EXPECT_FALSE(fs::exists(out)) << args;
    EXPECT_TRUE(TempFiles(dir.path()).empty()) << args;
  }
  // The bounds themselves are taken.
  const Outcome o = Shell(dir, LocalizeCommand(run, out) + " --threads 2 --budget-ms 0 --seed 18446744073709551615");
  EXPECT_EQ(o.exit_code, 0) << o.log;
  EXPECT_NE(o.log.find("seed 18446744073709551615"), std::string::npos) << o.log;
  EXPECT_NE(o.log.find("2 threads"), std::string::npos) << o.log;
}

// ---- camera.yaml and the profile ---------------------------------------------------------

// The AR.Drone camera of firmware_cfg/, with one line replaced.
std::string CameraText(const std::string& from = "", const std::string& to = "") {
  std::string text = ReadText(std::string(MAVLOC_SOURCE_DIR) + "/firmware_cfg/cameras/ardrone2_front.yaml");
  if (from.empty()) return text;
  const size_t at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  return at == std::string::npos ? text : text.replace(at, from.size(), to);
}

// Every number of camera.yaml is range-checked with the file and the key
// named; a key given twice is refused (FileStorage would keep one silently).
TEST(FaultsFiles, CameraNumbersOutOfRangeAndDuplicatedKeysAreRefused) {
  ScratchDir dir("camera");
  const std::string path = dir.File("camera.yaml");
  WriteText(path, CameraText());
  EXPECT_NO_THROW(ReadCameraYaml(path)) << "the AR.Drone camera is valid";
  const std::string k = "data: [ 558.27, 0., 329.00, 0., 558.61, 178.92, 0., 0., 1. ]";
  const std::string d = "data: [ -0.514, 0.277, 0.0004, -0.0001, 0. ]";
  const std::vector<std::pair<std::pair<std::string, std::string>, std::string>> cases = {
      {{"image_width: 640", "image_width: 60000"}, "image_width = 60000 is outside [16, 8192]"},
      {{"image_width: 640", "image_width: 2000000000"}, "image_width"},
      {{"image_height: 360", "image_height: 8"}, "image_height = 8 is outside"},
      {{"image_height: 360", "image_height: -360"}, "image_height"},
      {{k, "data: [ 1e-300, 0., 329.00, 0., 558.61, 178.92, 0., 0., 1. ]"}, "fx"},
      {{k, "data: [ 1e300, 0., 329.00, 0., 558.61, 178.92, 0., 0., 1. ]"}, "fx"},
      {{k, "data: [ 558.27, 0., 329.00, 0., 1e9, 178.92, 0., 0., 1. ]"}, "fy"},
      {{k, "data: [ 558.27, 0., 1e12, 0., 558.61, 178.92, 0., 0., 1. ]"}, "cx = 1e+12 is outside [0, 640]"},
      {{k, "data: [ 558.27, 0., 329.00, 0., 558.61, -5, 0., 0., 1. ]"}, "cy"},
      {{k, "data: [ 558.27, 0., 329.00, 0., 558.61, .nan, 0., 0., 1. ]"}, "camera_matrix"},
      {{d, "data: [ 1e6, 0.277, 0.0004, -0.0001, 0. ]"}, "k1 = 1e+06 is outside [-50, 50]"},
      {{d, "data: [ -0.514, 0.277, 0.9, -0.0001, 0. ]"}, "p1"},
      {{d, "data: [ -0.514, 0.277, 0.0004, -0.0001, -60 ]"}, "k3"},
      {{d, "data: [ -2.0, 0.0, 0.0, 0.0, 0.0 ]"}, "fold the image"},
      {{"image_height: 360", "image_height: 360\nimage_width: 320"}, "duplicated key 'image_width'"},
      {{"   cols: 3", "   cols: 3\n   rows: 3"}, "duplicated key 'rows'"},
      // Text OpenCV's reader mishandles: a document marker with text after it
      // (found by fuzzing: it hung the parser), a control character.
      {{"image_width: 640", "image_width: 640\n---%:1\n\xee---"}, "a document marker other than one '---'"},
      {{"image_width: 640", "image_width: 6\x01" "40"}, "control character 1"},
      // Both hung the parser too (fuzzing): NUL bytes in a comment, and a
      // line that is neither a key nor inside a [ ] list.
      {{"image_width: 640", std::string("image_width: 640 # a\0b", 22)}, "a NUL byte"},
      {{"image_width: 640", "image_width: 640\n a:[4,7]\nRoc-"}, "neither 'key: value' nor inside a [ ] list"},
      {{d, "data: [ -0.514, 0.277, 0.0004, -0.0001, 0. ] ]"}, "closes nothing"},
  };
  for (const auto& [edit, needle] : cases) {
    WriteText(path, CameraText(edit.first, edit.second));
    try {
      ReadCameraYaml(path);
      ADD_FAILURE() << "accepted: " << edit.second;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << needle << " in " << e.what();
    }
  }
  // The same nested key under two parents is not a duplicate (the file above has rows in three matrices).
  WriteText(path, CameraText());
  EXPECT_NO_THROW(CheckYamlText(path));
}

// The program refuses such a camera at start, naming it, before it
// allocates anything for that size.
TEST(FaultsFiles, TheProgramRefusesAHugeCameraAtStart) {
  SKIP_WITHOUT(kLocalize);
  ScratchDir dir("camera_run");
  const RunFiles run = MakeRun(dir, 2);
  WriteText(dir.File("camera.yaml"), CameraText("image_width: 640", "image_width: 60000"));
  const Outcome o = Shell(dir, LocalizeCommand(run, dir.File("poses.csv"), "--camera " + dir.File("camera.yaml")));
  EXPECT_EQ(o.exit_code, 2) << o.log;
  EXPECT_NE(o.log.find(dir.File("camera.yaml") + ": image_width = 60000 is outside [16, 8192]"), std::string::npos)
      << o.log;
}

RuntimeProfile LoadProfileText(const ScratchDir& dir, const std::string& body) {
  const std::string path = dir.File("profile.yaml");
  WriteText(path, "%YAML:1.0\n---\n" + body);
  return RuntimeProfile::Load(path);
}

// Profile numbers: the seed is digits only, counts have upper bounds (their
// capacity or a stated cap), a key given twice is refused; each message
// names the file and the key.
TEST(FaultsFiles, ProfileNumbersOutOfRangeAndDuplicatedKeysAreRefused) {
  ScratchDir dir("profile");
  EXPECT_EQ(LoadProfileText(dir, "seed: \"18446744073709551615\"\n").seed, 18446744073709551615ull);
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"seed: \"-5\"\n", "seed"},
      {"seed: \" 5\"\n", "seed"},
      {"seed: -5\n", "seed"},
      {"verify_min_matches: 2000000000\n", "verify_min_matches must be <= max_matches"},
      {"max_ransac_iterations: 2000000000\n", "max_ransac_iterations must be in [1, 100000]"},
      {"monte_carlo_subsets: 2000000000\n", "monte_carlo_subsets"},
      {"monte_carlo_min_valid: 500\n", "monte_carlo_min_valid must be <= monte_carlo_subsets"},
      {"vo_max_ransac_iterations: 0\n", "vo_max_ransac_iterations"},
      {"budget_ms: .nan\n", "budget_ms"},
      {"threads: 1\nmax_keypoints: 500\nthreads: 2\n", "duplicated key 'threads' (first on line 3)"},
  };
  for (const auto& [body, needle] : cases) {
    try {
      LoadProfileText(dir, body);
      ADD_FAILURE() << "accepted: " << body;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(dir.File("profile.yaml")), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << needle << " in " << e.what();
    }
  }
}

// The memory the maxima need is computed before anything is allocated and
// refused above max_memory_mb, naming the profile and the largest term; the
// defaults with the AR.Drone camera need far less than the limit.
TEST(FaultsFiles, TheMemoryTheMaximaNeedIsRefusedAboveTheLimit) {
  const RuntimeProfile defaults;
  const double default_mib = ProfileMemoryBytes(defaults, 640, 360).total() / (1 << 20);
  EXPECT_LT(default_mib, 100);
  EXPECT_TRUE(CheckProfileMemory(defaults, 640, 360).empty());
  RuntimeProfile big;
  big.max_candidates = 256;
  big.max_db_features_per_cutout = 4194304;
  EXPECT_TRUE(big.Check().empty()) << "each maximum is in its range";
  EXPECT_GT(ProfileMemoryBytes(big, 640, 360).total(), 8e9) << "256 x 4194304 spans of 2 floats";
  const std::string why = CheckProfileMemory(big, 640, 360);
  EXPECT_NE(why.find("above max_memory_mb 1024"), std::string::npos) << why;
  EXPECT_NE(why.find("max_candidates x max_db_features_per_cutout"), std::string::npos) << why;
  big.max_memory_mb = 16384;
  EXPECT_TRUE(CheckProfileMemory(big, 640, 360).empty()) << "a stated larger limit takes it";
  EXPECT_FALSE(CheckProfileMemory(defaults, 8192, 8192).empty()) << "an 8192 x 8192 camera needs 2 GiB of images";

  SKIP_WITHOUT(kLocalize);
  ScratchDir dir("memory_run");
  const RunFiles run = MakeRun(dir, 2);
  WriteText(dir.File("profile.yaml"),
            "%YAML:1.0\n---\nmax_candidates: 256\nglobal_candidates: 8\nmax_db_features_per_cutout: 4194304\n");
  const Outcome o = Shell(dir, LocalizeCommand(run, dir.File("poses.csv"), "--profile " + dir.File("profile.yaml")));
  EXPECT_EQ(o.exit_code, 2) << o.log;
  EXPECT_NE(o.log.find(dir.File("profile.yaml") + ": the maxima need about"), std::string::npos) << o.log;
  EXPECT_FALSE(fs::exists(dir.File("poses.csv")));
}

// ---- tile contents behind a valid checksum ----------------------------------------------

// Where a scalar field of a FlatBuffers table is stored (nullptr when it
// holds its default and is not written); generated tables derive privately
// from flatbuffers::Table, at the same address.
template <typename T>
const uint8_t* FieldAddress(const T* table, flatbuffers::voffset_t field) {
  return reinterpret_cast<const flatbuffers::Table*>(table)->GetAddressOf(field);
}

// A tile's bytes with the payload's FlatBuffer at hand, to change values in
// place and forge both checksums afterwards.
struct ForgedTile {
  std::string bytes;
  const fb::Tile* root() const { return fb::GetTile(bytes.data() + kTilePayloadOffset); }
  // Byte offset in `bytes` of something inside the payload.
  size_t OffsetOf(const void* p) const { return static_cast<size_t>(static_cast<const char*>(p) - bytes.data()); }
  void Put(size_t offset, const void* data, size_t size) { bytes.replace(offset, size, static_cast<const char*>(data), size); }
  void WriteWithChecksums(const std::string& path) {
    TileHeader h;
    std::memcpy(&h, bytes.data(), sizeof h);
    h.payload_checksum = Xxh64(bytes.data() + kTilePayloadOffset, h.payload_size);
    h.header_checksum = TileHeaderChecksum(h);
    std::memcpy(bytes.data(), &h, sizeof h);
    WriteText(path, bytes);
  }
};

// The checksum is an integrity check, not the validation: with it forged
// over changed contents, NaN or infinite keypoints and 3D points, an unknown
// cutout kind or descriptor type and an unknown CRS are still refused, each
// naming the tile and what is wrong.
TEST(FaultsTile, ForgedChecksumsDoNotCarryBadValuesIn) {
  ScratchDir dir("forged");
  const RunFiles run = MakeRun(dir, 1);
  ASSERT_NO_THROW(TileReader::Open(run.tile));
  const std::string original = ReadText(run.tile);
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  const uint8_t bad_kind = 7, bad_type = 9;
  struct Forgery {
    std::string what, needle;
    std::function<void(ForgedTile*)> change;
  };
  const std::vector<Forgery> forgeries = {
      {"NaN keypoint x", "keypoint 5 has a non-finite",
       [&](ForgedTile* t) { t->Put(t->OffsetOf(t->root()->keypoints()->Get(5)), &nan, sizeof nan); }},
      {"infinite keypoint size", "keypoint 0 has a non-finite",
       [&](ForgedTile* t) { t->Put(t->OffsetOf(t->root()->keypoints()->Get(0)) + 8, &inf, sizeof inf); }},
      {"NaN 3D point", "3D point 41 is not finite",
       [&](ForgedTile* t) { t->Put(t->OffsetOf(t->root()->points3d()->Get(41)) + 4, &nan, sizeof nan); }},
      {"unknown cutout kind", "cutout 1 has the unknown kind 7",
       [&](ForgedTile* t) {
         const auto* c = t->root()->cutouts()->Get(1);
         ASSERT_NE(FieldAddress(c, fb::Cutout::VT_KIND), nullptr);
         t->Put(t->OffsetOf(FieldAddress(c, fb::Cutout::VT_KIND)), &bad_kind, 1);
       }},
      {"unknown descriptor type", "unknown descriptor type 9",
       [&](ForgedTile* t) {
         t->Put(t->OffsetOf(FieldAddress(t->root(), fb::Tile::VT_DESCRIPTOR_TYPE)), &bad_type, 1);
       }},
      {"unknown CRS", "crs 'EPSG:99999' is not EPSG:21781 (LV03) or EPSG:2056 (LV95)",
       [&](ForgedTile* t) { t->Put(t->OffsetOf(t->root()->crs()->data()), "EPSG:99999", 10); }},
  };
  for (const Forgery& f : forgeries) {
    ForgedTile tile{original};
    f.change(&tile);
    ASSERT_NE(tile.bytes, original) << f.what;
    const std::string path = dir.File("forged.mavdb");
    tile.WriteWithChecksums(path);
    try {
      TileReader::Open(path);
      ADD_FAILURE() << "opened a tile with " << f.what;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(f.needle), std::string::npos) << f.what << ": " << e.what();
      EXPECT_EQ(std::string(e.what()).find("checksum"), std::string::npos) << "the checksum was forged: " << e.what();
    }
  }
}

// ---- the tools ---------------------------------------------------------------------------

const std::string kBin = std::string(MAVLOC_BIN_DIR) + "/";

// A dataset folder with the ground truth of flight f1 (`frames` frames) and
// the poses.csv of a run that got them all.
struct EvalFiles {
  std::string dataset;
  std::vector<FrameTruth> truth;
  std::vector<PoseRecord> poses;
};

EvalFiles MakeEval(const ScratchDir& dir, int frames) {
  EvalFiles e;
  e.dataset = dir.File("dataset");
  fs::create_directories(fs::path(e.dataset) / "groundtruth" / "flights");
  for (int i = 0; i < frames; ++i) {
    FrameTruth t;
    t.frame_id = 10 + i;
    t.t_s = 0.5 * i;
    t.world_from_cam.position = Vec3(683800 + i, 247900, 470);
    e.truth.push_back(t);
    PoseRecord p;
    p.frame_id = t.frame_id;
    p.t_s = t.t_s;
    p.status = PoseStatus::kOk;
    p.source = PoseSource::kGlobal;
    p.has_pose = true;
    p.world_from_cam = t.world_from_cam;
    p.covariance.setIdentity();
    e.poses.push_back(p);
  }
  WriteFrameTruth(e.dataset + "/groundtruth/flights/f1.csv", e.truth);
  return e;
}

Outcome Eval(const ScratchDir& dir, const EvalFiles& e, const std::vector<PoseRecord>& poses,
             const std::string& extra = "") {
  WritePoses(dir.File("poses.csv"), poses);
  return Shell(dir, kBin + "mavloc-eval --dataset " + e.dataset + " --flight f1 --poses " + dir.File("poses.csv") +
                        " " + extra);
}

// mavloc-eval scores only a poses.csv of one row per frame in the flight's
// order: rows missing, reversed, repeated or with a negative variance are
// refused (exit 1) with the file and the row named; --partial scores a run
// that ended early.
TEST(FaultsTools, EvalRefusesMissingReversedRowsAndNegativeVariances) {
  SKIP_WITHOUT(kBin + "mavloc-eval");
  ScratchDir dir("eval");
  const EvalFiles e = MakeEval(dir, 10);
  const Outcome good = Eval(dir, e, e.poses);
  ASSERT_EQ(good.exit_code, 0) << good.log;
  EXPECT_NE(good.out.find("100.0%"), std::string::npos) << good.out;

  std::vector<PoseRecord> half;
  for (size_t i = 0; i < e.poses.size(); i += 2) half.push_back(e.poses[i]);
  std::vector<PoseRecord> reversed(e.poses.rbegin(), e.poses.rend());
  std::vector<PoseRecord> head(e.poses.begin(), e.poses.begin() + 5);
  std::vector<PoseRecord> negative = e.poses;
  negative[3].covariance(1, 1) = -0.5;
  const std::string poses = dir.File("poses.csv");
  const std::vector<std::pair<const std::vector<PoseRecord>*, std::string>> cases = {
      {&half, poses + ": row 2 (frame_id 12): 1 frame(s) before it have no row (from frame_id 11)"},
      {&reversed, poses + ": row 2 (frame_id 18): out of the flight's order (after frame_id 19)"},
      {&head, poses + ": 5 frame(s) after the last row (frame_id 14) have no row"},
      {&negative, poses + ":5:"},
  };
  for (const auto& [rows, needle] : cases) {
    const Outcome o = Eval(dir, e, *rows);
    EXPECT_EQ(o.exit_code, 1) << needle << "\n" << o.log << o.out;
    EXPECT_NE(o.log.find(needle), std::string::npos) << needle << " in\n" << o.log;
    EXPECT_EQ(o.out.find("recall"), std::string::npos) << "no table for a refused file";
  }
  EXPECT_NE(Eval(dir, e, negative).log.find("cov_NN -0.5 is negative"), std::string::npos);
  // --partial: the frames after the last row count as failures.
  const Outcome partial = Eval(dir, e, head, "--partial");
  EXPECT_EQ(partial.exit_code, 0) << partial.log;
  EXPECT_NE(partial.out.find("50.0%"), std::string::npos) << partial.out;
  EXPECT_EQ(Eval(dir, e, half, "--partial").exit_code, 1) << "a gap is not a run that ended early";
}

// mavloc-match on an image too small to match: one message naming the
// file, exit 1, no OpenCV assertion.
TEST(FaultsTools, MatchRefusesATinyImageByName) {
  SKIP_WITHOUT(kBin + "mavloc-match");
  ScratchDir dir("match");
  cv::Mat big(240, 320, CV_8UC1);
  cv::randu(big, 0, 255);
  cv::imwrite(dir.File("big.png"), big);
  for (const int side : {1, 20}) {
    cv::imwrite(dir.File("tiny.png"), cv::Mat(side, side, CV_8UC1, cv::Scalar(128)));
    const Outcome o = Shell(dir, kBin + "mavloc-match " + dir.File("tiny.png") + " " + dir.File("big.png") +
                                     " --out " + dir.File("m.csv"));
    EXPECT_EQ(o.exit_code, 1) << o.log;
    EXPECT_NE(o.log.find(dir.File("tiny.png") + ": the image is " + std::to_string(side) + " x " +
                         std::to_string(side) + " pixels"),
              std::string::npos)
        << o.log;
    EXPECT_EQ(o.log.find("OpenCV"), std::string::npos) << o.log;
    EXPECT_EQ(Lines(o.log).size(), 1u) << o.log;
  }
}

// mavloc-geo refuses points outside the area where LV03/LV95 mean anything,
// from WGS84 and from the grids, on the command line and in CSV (naming the
// row).
TEST(FaultsTools, GeoRefusesPointsOutsideTheSwissGrids) {
  SKIP_WITHOUT(kBin + "mavloc-geo");
  ScratchDir dir("geo");
  const std::string geo = kBin + "mavloc-geo ";
  const Outcome inside = Shell(dir, geo + "--from wgs84 --to lv03 47.376645 8.548712 0");
  EXPECT_EQ(inside.exit_code, 0) << inside.log;
  for (const std::string& args : {std::string("--from wgs84 --to lv03 -45 170"), std::string("--from wgs84 --to lv95 10 8.5"),
                                  std::string("--from lv03 --to wgs84 100 100"),
                                  std::string("--from lv95 --to lv03 2683000 2248000")}) {
    const Outcome o = Shell(dir, geo + args);
    EXPECT_EQ(o.exit_code, 1) << args << "\n" << o.out;
    EXPECT_NE(o.log.find("outside the LV03/LV95 area"), std::string::npos) << args << ": " << o.log;
    EXPECT_TRUE(o.out.empty()) << args << ": " << o.out;
  }
  WriteText(dir.File("in.csv"), "lat,lon\n47.3,8.5\n-45,170\n");
  const Outcome csv = Shell(dir, geo + "--from wgs84 --to lv95 < " + dir.File("in.csv"));
  EXPECT_EQ(csv.exit_code, 1);
  EXPECT_NE(csv.log.find("stdin:3:1"), std::string::npos) << csv.log;
}

}  // namespace
}  // namespace mavloc
