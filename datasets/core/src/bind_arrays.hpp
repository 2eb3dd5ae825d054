// Binding helpers of the data floor: numpy arrays in and out, and the SceneData every tracer
// reads, as one bound type. Only datasets/core headers here (methods/core/src/ builds the
// tracer bindings on top of this file, never the other way round).
#pragma once
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>

#include <cstdint>
#include <initializer_list>
#include <vector>

#include "dispbench/scene_data.hpp"

namespace dispbench::bind {

namespace nb = nanobind;

template <class T>
using In = nb::ndarray<const T, nb::c_contig, nb::device::cpu>;

template <class T>
std::vector<T> copy(const In<T>& a) {
    if (!a.is_valid()) return {};
    const T* p = a.data();
    return std::vector<T>(p, p + a.size());
}

// A numpy array that owns a heap vector.
template <class T>
nb::ndarray<nb::numpy, T> out(std::vector<T>&& v, std::initializer_list<size_t> shape) {
    auto* heap = new std::vector<T>(std::move(v));
    nb::capsule owner(heap, [](void* p) noexcept { delete static_cast<std::vector<T>*>(p); });
    return nb::ndarray<nb::numpy, T>(heap->data(), shape, owner);
}

}  // namespace dispbench::bind
