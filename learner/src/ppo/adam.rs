//! Adam (Kingma & Ba 2015) with bias correction, over candle `Var`s, with its state exposed so
//! checkpoints can save and restore it (candle's own `AdamW` keeps its moments private).

use candle_core::{Result, Tensor, Var};
use pushback_common::tensors::{TensorBag, TensorError};

pub struct Adam {
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// Steps taken so far (bias correction uses it).
    pub t: u64,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
}

impl Adam {
    pub fn new(vars: &[(String, Var)], eps: f64) -> Result<Self> {
        let zeros = |(_, v): &(String, Var)| v.as_tensor().zeros_like();
        Ok(Adam {
            beta1: 0.9,
            beta2: 0.999,
            eps,
            t: 0,
            m: vars.iter().map(zeros).collect::<Result<_>>()?,
            v: vars.iter().map(zeros).collect::<Result<_>>()?,
        })
    }

    /// One step with step size `lr`; `grads[i]` belongs to `vars[i]` (None: no gradient).
    pub fn step(
        &mut self,
        vars: &[(String, Var)],
        grads: &[Option<Tensor>],
        lr: f64,
    ) -> Result<()> {
        self.t += 1;
        let t = self.t as i32;
        let c1 = 1.0 / (1.0 - self.beta1.powi(t));
        let c2 = 1.0 / (1.0 - self.beta2.powi(t));
        for (i, ((_, var), g)) in vars.iter().zip(grads).enumerate() {
            let Some(g) = g else { continue };
            self.m[i] = self.m[i]
                .affine(self.beta1, 0.0)?
                .add(&g.affine(1.0 - self.beta1, 0.0)?)?;
            self.v[i] = self.v[i]
                .affine(self.beta2, 0.0)?
                .add(&g.sqr()?.affine(1.0 - self.beta2, 0.0)?)?;
            let m_hat = self.m[i].affine(c1, 0.0)?;
            let v_hat = self.v[i].affine(c2, 0.0)?;
            let update = m_hat.div(&v_hat.sqrt()?.affine(1.0, self.eps)?)?;
            var.set(&var.as_tensor().sub(&update.affine(lr, 0.0)?)?)?;
        }
        Ok(())
    }

    pub fn write_to(&self, vars: &[(String, Var)], bag: &mut TensorBag) -> Result<()> {
        for (i, (name, _)) in vars.iter().enumerate() {
            for (kind, t) in [("m", &self.m[i]), ("v", &self.v[i])] {
                let shape = t.dims().to_vec();
                bag.insert_f32(
                    format!("adam.{kind}.{name}"),
                    shape,
                    t.flatten_all()?.to_vec1()?,
                );
            }
        }
        bag.insert_f64("adam.t", vec![1], vec![self.t as f64]);
        Ok(())
    }

    pub fn read_from(
        &mut self,
        vars: &[(String, Var)],
        bag: &TensorBag,
    ) -> std::result::Result<(), TensorError> {
        let dev = candle_core::Device::Cpu;
        for (i, (name, var)) in vars.iter().enumerate() {
            let shape = var.as_tensor().dims().to_vec();
            for kind in ["m", "v"] {
                let data = bag.f32(&format!("adam.{kind}.{name}"), &shape)?;
                let t = Tensor::from_slice(data, shape.as_slice(), &dev)
                    .map_err(|e| TensorError::Format(e.to_string()))?;
                if kind == "m" {
                    self.m[i] = t;
                } else {
                    self.v[i] = t;
                }
            }
        }
        self.t = bag.f64("adam.t", &[1])?[0] as u64;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn first_step_moves_each_weight_by_lr() {
        // With bias correction, step 1 is lr · g/|g| (up to ε): the textbook property of Adam.
        let var = Var::from_tensor(&Tensor::new(&[1.0f32, -2.0], &Device::Cpu).unwrap()).unwrap();
        let vars = vec![("w".to_string(), var.clone())];
        let mut adam = Adam::new(&vars, 1e-8).unwrap();
        let g = Tensor::new(&[0.5f32, -3.0], &Device::Cpu).unwrap();
        adam.step(&vars, &[Some(g)], 0.1).unwrap();
        let w: Vec<f32> = var.as_tensor().to_vec1().unwrap();
        assert!(
            (w[0] - 0.9).abs() < 1e-5 && (w[1] + 1.9).abs() < 1e-5,
            "{w:?}"
        );
    }

    #[test]
    fn state_round_trips() {
        let var =
            Var::from_tensor(&Tensor::new(&[1.0f32, 2.0, 3.0], &Device::Cpu).unwrap()).unwrap();
        let vars = vec![("w".to_string(), var)];
        let mut a = Adam::new(&vars, 1e-5).unwrap();
        let g = Tensor::new(&[0.1f32, 0.2, 0.3], &Device::Cpu).unwrap();
        a.step(&vars, &[Some(g.clone())], 0.01).unwrap();
        let mut bag = TensorBag::default();
        a.write_to(&vars, &mut bag).unwrap();
        let mut b = Adam::new(&vars, 1e-5).unwrap();
        b.read_from(&vars, &bag).unwrap();
        assert_eq!(b.t, 1);
        let mut bag2 = TensorBag::default();
        b.write_to(&vars, &mut bag2).unwrap();
        assert_eq!(bag, bag2);
    }
}
