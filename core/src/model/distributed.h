// A data-parallel process group for training: one rank of a c10d ProcessGroupGloo (PyTorch's collective engine,
// from libtorch) that meets its peers through a TCPStore served by rank 0 at master_addr:master_port.
//
// Contract: every collective is called by every rank in the same order with tensors of the same shapes. A peer
// that dies or does not answer within options.timeout_seconds makes the pending call (and the constructor, when
// a rank never joins) throw rewam::Error naming this rank, the operation and the address.
#pragma once

#include <torch/torch.h>

#include <memory>
#include <string>
#include <vector>

#include "rewam/core/model.h"

namespace rewam::model::detail {

class DistGroup {
 public:
  explicit DistGroup(const DistributedOptions& options);
  ~DistGroup();
  DistGroup(const DistGroup&) = delete;
  DistGroup& operator=(const DistGroup&) = delete;

  [[nodiscard]] int rank() const { return options_.rank; }
  [[nodiscard]] int size() const { return options_.world_size; }

  // Element-wise sum over the ranks, in place, of float tensors (contiguous, any shapes): the tensors are copied
  // into flat buckets of at most kBucketFloats floats (a larger tensor is a bucket of its own), every bucket is
  // all-reduced (launched together, then awaited), and the sums are copied back.
  void AllReduceSum(const std::vector<torch::Tensor>& tensors, const std::string& what);
  // Element-wise maximum over the ranks of a double tensor, in place.
  void AllReduceMax(torch::Tensor& values, const std::string& what);
  void Barrier(const std::string& what);

  static constexpr int64_t kBucketFloats = int64_t{25} << 18;  // 25 MiB of float32, DDP's default bucket

 private:
  struct Impl;
  DistributedOptions options_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace rewam::model::detail
