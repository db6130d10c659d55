#include "runtime/pipeline.h"

#include <condition_variable>
#include <cstdio>
#include <cstring>
#include <exception>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "runtime/frame_probe.h"

namespace mavloc {
namespace {

// Everything the solver side does with one prepared frame.
class Emitter {
 public:
  Emitter(Localizer& localizer, PosesSink& sink, const PipelineOptions& options, TimingCounters* counters,
          PipelineStats* stats, TrackingStage* tracking)
      : localizer_(localizer), sink_(sink), options_(options), counters_(counters), stats_(stats),
        tracking_(tracking) {
    Localizer::PrepareRecord(&record_);
  }

  void Emit(const PreparedFrame& frame) {
    StageTimes times = frame.times;
    if (tracking_) tracking_->RunOdometry(frame, &times);
    localizer_.Solve(frame, &record_, &times);
    if (tracking_) {
      tracking_->Fuse(frame, &record_, &times);
      if (tracking_->feeds_prior() && tracking_->tracker().tracking())
        localizer_.SetPrior(tracking_->tracker().world_from_cam(), frame.t_s);
    }
    StageClock clock;
    if (sink_.Write(record_)) {
      ++stats_->rows_written;
    } else if (stats_->write_errors++ == 0) {
      std::fprintf(stderr, "mavloc-localize: %s: write failed at frame %lld, after %zu rows: %s%s\n",
                   sink_.path().c_str(), frame.frame_id, sink_.rows(), std::strerror(sink_.error_number()),
                   options_.keep_going_without_output ? "; no more rows are written, the poses still go out" : "");
    }
    if (options_.output) options_.output->Publish(frame, record_, tracking_);
    clock.Lap(&times, Stage::kOutput);
    times[Stage::kTotal] = record_.ms;
    counters_->Add(times);
    ++stats_->frames;
    ++stats_->by_status[static_cast<int>(record_.status)];
    ++stats_->by_source[static_cast<int>(record_.source)];
    FrameDone(frame.frame_id);
    if (record_.status == PoseStatus::kBadFrame) {
      if (logged_ < options_.max_logged_messages)
        std::fprintf(stderr, "mavloc-localize: bad frame %lld: %s\n", frame.frame_id, frame.message.c_str());
      else if (logged_ == options_.max_logged_messages)
        std::fprintf(stderr, "mavloc-localize: more bad frames; only counted from now on\n");
      ++logged_;
    }
    if (options_.verbose) {
      const SolveInfo& i = localizer_.last_info();
      std::fprintf(stderr, "frame %lld: %s prior=%s cand=%d matches=%d verified=%d inliers=%d %s%.1f ms\n",
                   frame.frame_id, ToString(record_.status), PriorKindName(i.prior), i.candidates, i.matches,
                   i.verified, i.inliers, i.deadline_hit ? "deadline " : "", record_.ms);
      if (tracking_) {
        const OdometryInfo& vo = tracking_->odometry_info();
        const Tracker& tr = tracking_->tracker();
        std::fprintf(stderr, "  vo: %s%s%s matches=%d inliers=%d shared=%d chain=%d step_ratio=%.3f; track: %s%s%s scale=%.3f\n",
                     ToString(vo.status), vo.distrusted ? " (distrusted)" : vo.ambiguous ? " (planar, resolved)" : "",
                     vo.vertical_used ? " (vertical)" : "", vo.matches, vo.inliers, vo.shared_points, vo.chain_kept ? 1 : 0,
                     vo.step_ratio, ToString(tr.state()), tracking_->last_had_fix() ? " fix=" : "",
                     tracking_->last_had_fix() ? ToString(tracking_->last_fix_decision()) : "", tr.scale());
        const VerticalEstimate& v = tracking_->last_vertical();
        if (v.valid) {
          const Vec3 up_w = tr.world_from_cam().world_from_cam * v.up_in_cam;  // after the update
          std::fprintf(stderr, "  vertical: %s support=%d sigma=%.2f deg up=(%.5f %.5f %.5f) residual=%.2f deg\n",
                       tracking_->last_vertical_applied() ? "applied" : "gated out", v.support, RadToDeg(v.sigma_rad),
                       v.up_in_cam.x(), v.up_in_cam.y(), v.up_in_cam.z(),
                       RadToDeg(std::acos(std::clamp(up_w.z(), -1.0, 1.0))));
        }
      }
    }
  }

 private:
  Localizer& localizer_;
  PosesSink& sink_;
  const PipelineOptions& options_;
  TimingCounters* counters_;
  PipelineStats* stats_;
  TrackingStage* tracking_;
  PoseRecord record_;
  int logged_ = 0;
};

// Whether the run ends before the next frame is read.
bool ShouldStop(const PipelineOptions& options, const PosesSink& sink) {
  if (options.interrupt && options.interrupt->load(std::memory_order_relaxed) != 0) return true;
  return sink.failed() && !options.keep_going_without_output;
}

// A fixed-capacity FIFO of slot indices (no allocation after construction).
class IndexQueue {
 public:
  explicit IndexQueue(int capacity) : items_(static_cast<size_t>(capacity)) {}
  bool empty() const { return size_ == 0; }
  void Push(int v) {
    items_[(head_ + size_) % items_.size()] = v;
    ++size_;
  }
  int Pop() {
    const int v = items_[head_];
    head_ = (head_ + 1) % items_.size();
    --size_;
    return v;
  }

 private:
  std::vector<int> items_;
  size_t head_ = 0, size_ = 0;
};

}  // namespace

void ForgetTimeInTheRing(PreparedFrame* frame, SteadyClock::time_point now) {
  if (frame->prepared == SteadyClock::time_point{} || now <= frame->prepared) return;
  const SteadyClock::duration waited = now - frame->prepared;
  frame->captured += waited;
  if (!frame->deadline.unlimited()) frame->deadline.at += waited;
  frame->prepared = now;
}

PipelineStats RunPipeline(FrameSource& source, FrontEnd& front, Localizer& localizer, PosesSink& sink,
                          const RuntimeProfile& profile, const PipelineOptions& options, TimingCounters* counters,
                          TrackingStage* tracking) {
  PipelineStats stats;
  const SteadyClock::time_point start = SteadyClock::now();
  Emitter emitter(localizer, sink, options, counters, &stats, tracking);
  Frame frame;

  if (options.threads <= 1) {
    PreparedFrame slot(profile.max_keypoints);
    while (!ShouldStop(options, sink)) {
      const FrameRead read = source.Next(&frame);
      if (read == FrameRead::kEnd) break;
      front.Prepare(read, frame, &slot);
      emitter.Emit(slot);
    }
    stats.wall_s = MsBetween(start, SteadyClock::now()) / 1000.0;
    if (options.interrupt) stats.interrupted_by = options.interrupt->load();
    return stats;
  }

  // ---- two threads ----
  const int slots_count = std::max(2, options.ring_slots);
  std::vector<std::unique_ptr<PreparedFrame>> slots;
  for (int i = 0; i < slots_count; ++i) slots.push_back(std::make_unique<PreparedFrame>(profile.max_keypoints));
  IndexQueue free_slots(slots_count), ready(slots_count + 1);
  for (int i = 0; i < slots_count; ++i) free_slots.Push(i);
  constexpr int kEndMarker = -1;
  std::mutex mutex;
  std::condition_variable slot_freed, slot_ready;
  bool stop = false;  // the solver side failed: the producer ends
  std::exception_ptr producer_error;

  std::thread producer([&] {
    try {
      for (;;) {
        int index;
        {
          std::unique_lock<std::mutex> lock(mutex);
          slot_freed.wait(lock, [&] { return !free_slots.empty() || stop; });
          if (stop) break;
          index = free_slots.Pop();
        }
        if (options.interrupt && options.interrupt->load(std::memory_order_relaxed) != 0) break;
        const FrameRead read = source.Next(&frame);
        if (read == FrameRead::kEnd) {
          std::lock_guard<std::mutex> lock(mutex);
          free_slots.Push(index);
          break;
        }
        front.Prepare(read, frame, slots[static_cast<size_t>(index)].get());
        slots[static_cast<size_t>(index)]->prepared = SteadyClock::now();
        {
          std::lock_guard<std::mutex> lock(mutex);
          ready.Push(index);
        }
        slot_ready.notify_one();
      }
    } catch (...) {
      producer_error = std::current_exception();
    }
    {
      std::lock_guard<std::mutex> lock(mutex);
      ready.Push(kEndMarker);
    }
    slot_ready.notify_one();
  });

  try {
    for (;;) {
      int index;
      {
        std::unique_lock<std::mutex> lock(mutex);
        slot_ready.wait(lock, [&] { return !ready.empty(); });
        index = ready.Pop();
      }
      if (index == kEndMarker) break;
      PreparedFrame& prepared = *slots[static_cast<size_t>(index)];
      if (!source.live()) ForgetTimeInTheRing(&prepared, SteadyClock::now());
      emitter.Emit(prepared);
      {
        std::lock_guard<std::mutex> lock(mutex);
        free_slots.Push(index);
        if (sink.failed() && !options.keep_going_without_output) stop = true;
      }
      slot_freed.notify_one();
      if (stop) break;
    }
  } catch (...) {
    {
      std::lock_guard<std::mutex> lock(mutex);
      stop = true;
    }
    slot_freed.notify_one();
    producer.join();
    throw;
  }
  producer.join();
  if (producer_error) std::rethrow_exception(producer_error);
  stats.wall_s = MsBetween(start, SteadyClock::now()) / 1000.0;
  if (options.interrupt) stats.interrupted_by = options.interrupt->load();
  return stats;
}

}  // namespace mavloc
