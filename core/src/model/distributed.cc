// DistGroup over c10d's Gloo backend (distributed.h).
#include "distributed.h"

#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>

#include <chrono>
#include <cstdio>
#include <cstdlib>

#include "rewam/core/error.h"

namespace rewam::model::detail {
namespace {

std::string FirstLineOf(const std::string& s) { return s.substr(0, s.find('\n')); }

std::string Seconds(double s) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g s", s);
  return buf;
}

bool IsLoopback(const std::string& host) {
  return host == "localhost" || host == "::1" || host.rfind("127.", 0) == 0;
}

[[noreturn]] void CollectiveFailed(const DistributedOptions& o, const std::string& what, const std::exception& e) {
  throw Error("distributed training: rank " + std::to_string(o.rank) + ": " + what +
              ": a peer died or did not answer within " + Seconds(o.timeout_seconds) +
              " (--dist-timeout): " + FirstLineOf(e.what()));
}

}  // namespace

struct DistGroup::Impl {
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> pg;
};

DistGroup::DistGroup(const DistributedOptions& options) : options_(options), impl_(std::make_unique<Impl>()) {
  options_.Validate();
  const auto timeout = std::chrono::milliseconds(static_cast<int64_t>(options_.timeout_seconds * 1000.0));
  // The store (rank 0 serves it, the others connect) and then Gloo's full mesh of connections.
  const std::string failed = "distributed training: rank " + std::to_string(options_.rank) + " of " +
                             std::to_string(options_.world_size) + " (master " + options_.master_addr + ":" +
                             std::to_string(options_.master_port) +
                             "): the group did not assemble (a rank never joined or cannot be reached) within " +
                             Seconds(options_.timeout_seconds) + " (--dist-timeout): ";
  try {
    c10d::TCPStoreOptions so;
    so.port = static_cast<std::uint16_t>(options_.master_port);
    so.isServer = options_.rank == 0;
    so.numWorkers = static_cast<std::size_t>(options_.world_size);
    so.waitWorkers = true;
    so.timeout = timeout;
    impl_->store = c10::make_intrusive<c10d::TCPStore>(options_.master_addr, so);
  } catch (const std::exception& e) {
    throw Error(failed + FirstLineOf(e.what()));
  }
  try {
    auto po = c10d::ProcessGroupGloo::Options::create(timeout);
    // The transport binds to GLOO_SOCKET_IFNAME when set (multi-host), to loopback for a loopback master, else
    // to the address this machine's hostname resolves to.
    const char* ifname = std::getenv("GLOO_SOCKET_IFNAME");
    if (ifname && *ifname)
      po->devices.push_back(c10d::ProcessGroupGloo::createDeviceForInterface(ifname));
    else if (IsLoopback(options_.master_addr))
      po->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1"));
    else
      po->devices.push_back(c10d::ProcessGroupGloo::createDefaultDevice());
    po->threads = 1;
    impl_->pg = c10::make_intrusive<c10d::ProcessGroupGloo>(impl_->store, options_.rank, options_.world_size, po);
  } catch (const std::exception& e) {
    throw Error(failed + FirstLineOf(e.what()));
  }
}

DistGroup::~DistGroup() = default;

void DistGroup::AllReduceSum(const std::vector<torch::Tensor>& tensors, const std::string& what) {
  torch::NoGradGuard no_grad;
  // Buckets of consecutive tensors.
  std::vector<std::pair<size_t, size_t>> ranges;
  for (size_t i = 0; i < tensors.size();) {
    size_t j = i;
    int64_t n = 0;
    while (j < tensors.size() && (j == i || n + tensors[j].numel() <= kBucketFloats)) n += tensors[j++].numel();
    ranges.emplace_back(i, j);
    i = j;
  }
  std::vector<torch::Tensor> buckets;
  std::vector<c10::intrusive_ptr<c10d::Work>> work;
  try {
    for (const auto& [a, b] : ranges) {
      std::vector<torch::Tensor> flat;
      for (size_t i = a; i < b; ++i) {
        if (tensors[i].scalar_type() != torch::kFloat || !tensors[i].is_contiguous())
          throw Error("distributed training: " + what + ": all-reduce expects contiguous float tensors");
        flat.push_back(tensors[i].view({-1}));
      }
      buckets.push_back(torch::cat(flat));
      std::vector<torch::Tensor> one{buckets.back()};
      work.push_back(impl_->pg->allreduce(one));
    }
    for (auto& w : work) w->wait();
  } catch (const Error&) {
    throw;
  } catch (const std::exception& e) {
    CollectiveFailed(options_, what, e);
  }
  for (size_t k = 0; k < ranges.size(); ++k) {
    int64_t off = 0;
    for (size_t i = ranges[k].first; i < ranges[k].second; ++i) {
      const int64_t n = tensors[i].numel();
      tensors[i].view({-1}).copy_(buckets[k].narrow(0, off, n));
      off += n;
    }
  }
}

void DistGroup::AllReduceMax(torch::Tensor& values, const std::string& what) {
  try {
    std::vector<torch::Tensor> one{values};
    c10d::AllreduceOptions o;
    o.reduceOp = c10d::ReduceOp::MAX;
    impl_->pg->allreduce(one, o)->wait();
  } catch (const std::exception& e) {
    CollectiveFailed(options_, what, e);
  }
}

void DistGroup::Barrier(const std::string& what) {
  try {
    impl_->pg->barrier()->wait();
  } catch (const std::exception& e) {
    CollectiveFailed(options_, what, e);
  }
}

}  // namespace rewam::model::detail
