//! Target networks: Polyak averaging of a plain (no-autodiff) copy toward the online module.

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::Tensor;

/// target <- tau * online + (1 - tau) * target, parameter by parameter in visiting order.
///
/// The online values are taken with `.inner()`: otherwise the target would join the autodiff
/// graph and the next backward pass would find its tape consumed.
pub fn soft_update<M: Module>(target: M, online: &M, tau: f64) -> M {
    let mut collect = Collect(Vec::new());
    online.visit(&mut collect);
    let mut blend = Blend {
        online: collect.0.into_iter(),
        tau: tau as f32,
    };
    let target = target.map(&mut blend);
    debug_assert!(
        blend.online.next().is_none(),
        "online and target differ in shape"
    );
    target
}

struct Collect(Vec<Tensor<1>>);

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let value = param.val().inner();
        let n = value.shape().num_elements();
        self.0.push(value.reshape([n]));
    }
}

struct Blend {
    online: std::vec::IntoIter<Tensor<1>>,
    tau: f32,
}

impl ModuleMapper for Blend {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let online = self
            .online
            .next()
            .expect("target has more parameters than online");
        let tau = self.tau;
        param.map(|target| {
            let dims = target.dims();
            target.mul_scalar(1.0 - tau) + online.reshape(dims).mul_scalar(tau)
        })
    }
}
