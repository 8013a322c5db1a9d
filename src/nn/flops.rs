//! The matrix-product FLOPs the nets run, counted per thread where every Linear layer is
//! applied, so that `bench` can set an update's arithmetic against the core's measured peak.
//!
//! A layer of `rows x input -> output` costs `2 rows input output` forward; backward adds as
//! much again for the weight's gradient when the weight is tracked by autodiff, and for the
//! input's gradient when the input is. Element-wise work (activations, losses, Adam) is not
//! counted: it is memory-bound, not arithmetic-bound. burn's LSTM and attention modules, which
//! only the non-default summarizers use, are not counted either.

use burn::nn::Linear;
use burn::tensor::Tensor;
use std::cell::Cell;

thread_local! {
    static COUNTED: Cell<u64> = const { Cell::new(0) };
}

/// `layer` applied to `x`, its FLOPs counted.
pub fn forward<const D: usize>(layer: &Linear, x: Tensor<D>) -> Tensor<D> {
    let rows: usize = x.dims()[..D - 1].iter().product();
    let [input, output] = layer.weight.dims();
    let passes = 1 + u64::from(layer.weight.is_tracked()) + u64::from(x.is_tracked());
    let flops = 2 * (rows * input * output) as u64 * passes;
    COUNTED.with(|c| c.set(c.get() + flops));
    layer.forward(x)
}

/// The FLOPs counted on this thread since it started.
pub fn counted() -> u64 {
    COUNTED.with(Cell::get)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::LinearConfig;
    use burn::tensor::Device;

    #[test]
    fn a_tracked_layer_counts_its_backward_and_a_plain_one_does_not() {
        let device = Device::flex();
        let layer = LinearConfig::new(3, 5).init(&device);
        let x = Tensor::<2>::zeros([4, 3], &device);
        let before = counted();
        let _ = forward(&layer, x);
        assert_eq!(counted() - before, 2 * 4 * 3 * 5);

        let train = device.autodiff();
        let layer = LinearConfig::new(3, 5).init(&train);
        let x = Tensor::<3>::zeros([2, 4, 3], &train).require_grad();
        let before = counted();
        let _ = forward(&layer, x);
        assert_eq!(counted() - before, 3 * 2 * 2 * 4 * 3 * 5);
    }
}
