//! Adam (Kingma & Ba 2015) with bias correction, over candle `Var`s, with its state exposed so
//! checkpoints can save and restore it (candle's own `AdamW` keeps its moments private).

use candle_core::{Result, Tensor, Var};
use pushback_common::tensors::{TensorBag, TensorError};

#[derive(Clone, Debug)]
pub struct Adam {
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// Steps taken so far (bias correction uses it).
    pub t: u64,
    // Moments as plain f32 vectors: the update is a fused loop per variable instead of about ten
    // candle ops, which at these sizes (thousands of weights) is pure per-op overhead.
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
}

impl Adam {
    pub fn new(vars: &[(String, Var)], eps: f64) -> Result<Self> {
        let zeros = |(_, v): &(String, Var)| vec![0.0f32; v.as_tensor().elem_count()];
        Ok(Adam {
            beta1: 0.9,
            beta2: 0.999,
            eps,
            t: 0,
            m: vars.iter().map(zeros).collect(),
            v: vars.iter().map(zeros).collect(),
        })
    }

    /// Starts step `t + 1` at step size `lr` on gradients to be multiplied by `scale` (the
    /// global-norm clip; 1 leaves them exact): the constants every variable's step shares.
    pub fn begin_step(&mut self, lr: f64, scale: f32) -> StepCoefs {
        self.t += 1;
        let t = self.t as i32;
        StepCoefs {
            b1: self.beta1 as f32,
            b2: self.beta2 as f32,
            c1: (1.0 / (1.0 - self.beta1.powi(t))) as f32,
            c2: (1.0 / (1.0 - self.beta2.powi(t))) as f32,
            lr: lr as f32,
            eps: self.eps as f32,
            scale,
        }
    }

    /// One step with step size `lr`; `grads[i]` (host values, flattened) belongs to `vars[i]`;
    /// an empty one means no gradient, and that variable and its moments are left alone.
    pub fn step(&mut self, vars: &[(String, Var)], grads: &[Vec<f32>], lr: f64) -> Result<()> {
        self.step_scaled(vars, grads, lr, 1.0)
    }

    /// Clips `grads` to the global norm `max_norm` (as an update does) and takes one step;
    /// returns the norm before clipping, or `None` (no step) for a non-finite one.
    pub fn clip_and_step(
        &mut self,
        vars: &[(String, Var)],
        grads: &[Vec<f32>],
        max_norm: f64,
        lr: f64,
    ) -> Result<Option<f64>> {
        let norm = super::shard::global_norm(grads.iter().map(|g| super::shard::sum_sq(g)));
        if !norm.is_finite() {
            return Ok(None);
        }
        self.step_scaled(vars, grads, lr, (max_norm / (norm + 1e-6)).min(1.0) as f32)?;
        Ok(Some(norm))
    }

    /// [`Adam::step`] on the gradients times `scale`.
    pub fn step_scaled(&mut self, vars: &[(String, Var)], grads: &[Vec<f32>], lr: f64, scale: f32) -> Result<()> {
        let k = self.begin_step(lr, scale);
        for (i, ((_, var), g)) in vars.iter().zip(grads).enumerate() {
            step_var(var, g, &mut self.m[i], &mut self.v[i], &k)?;
        }
        Ok(())
    }

    /// The moments of the variables at `indices`, moved out so that another thread can step
    /// them ([`step_var`]); [`Adam::put`] returns them.
    pub fn take(&mut self, indices: &[usize]) -> Vec<Moments> {
        indices
            .iter()
            .map(|&i| Moments { index: i, m: std::mem::take(&mut self.m[i]), v: std::mem::take(&mut self.v[i]) })
            .collect()
    }

    pub fn put(&mut self, moments: Vec<Moments>) {
        for Moments { index, m, v } in moments {
            self.m[index] = m;
            self.v[index] = v;
        }
    }

    /// Whether every moment is finite (an overflowing gradient makes `v` infinite first).
    pub fn is_finite(&self) -> bool {
        self.m.iter().chain(&self.v).flatten().all(|x| x.is_finite())
    }

    pub fn write_to(&self, vars: &[(String, Var)], bag: &mut TensorBag) -> Result<()> {
        for (i, (name, var)) in vars.iter().enumerate() {
            let shape = var.as_tensor().dims().to_vec();
            bag.insert_f32(format!("adam.m.{name}"), shape.clone(), self.m[i].clone());
            bag.insert_f32(format!("adam.v.{name}"), shape, self.v[i].clone());
        }
        bag.insert_f64("adam.t", vec![1], vec![self.t as f64]);
        Ok(())
    }

    pub fn read_from(&mut self, vars: &[(String, Var)], bag: &TensorBag) -> std::result::Result<(), TensorError> {
        for (i, (name, var)) in vars.iter().enumerate() {
            let shape = var.as_tensor().dims().to_vec();
            self.m[i] = bag.f32(&format!("adam.m.{name}"), &shape)?.to_vec();
            self.v[i] = bag.f32(&format!("adam.v.{name}"), &shape)?.to_vec();
        }
        self.t = bag.f64("adam.t", &[1])?[0] as u64;
        Ok(())
    }
}

/// What every variable's update of one Adam step shares.
#[derive(Clone, Copy, Debug)]
pub struct StepCoefs {
    b1: f32,
    b2: f32,
    /// Bias corrections 1 / (1 − βᵗ).
    c1: f32,
    c2: f32,
    lr: f32,
    eps: f32,
    /// The gradient's clip factor, applied inside the loop (`g · 1` is `g` exactly).
    scale: f32,
}

/// One variable's moments while they are out of the optimiser.
#[derive(Debug)]
pub struct Moments {
    pub index: usize,
    pub m: Vec<f32>,
    pub v: Vec<f32>,
}

/// The step of one variable: its own weights and moments only, so the variables of one step can
/// be stepped on different threads with the same result. An empty `g` leaves it alone.
pub fn step_var(var: &Var, g: &[f32], m: &mut [f32], v: &mut [f32], k: &StepCoefs) -> Result<()> {
    if g.is_empty() {
        return Ok(());
    }
    let mut w: Vec<f32> = var.as_tensor().flatten_all()?.to_vec1()?;
    if w.len() != g.len() || m.len() != g.len() || v.len() != g.len() {
        candle_core::bail!("adam: gradient of {} values for a variable of {}", g.len(), w.len());
    }
    // Zipped slices (no index checks), so the loop vectorises.
    for (((w, m), v), &g) in w.iter_mut().zip(m.iter_mut()).zip(v.iter_mut()).zip(g) {
        let g = g * k.scale;
        *m = k.b1 * *m + (1.0 - k.b1) * g;
        *v = k.b2 * *v + (1.0 - k.b2) * g * g;
        *w -= k.lr * (*m * k.c1) / ((*v * k.c2).sqrt() + k.eps);
    }
    var.set(&Tensor::from_vec(w, var.as_tensor().shape(), var.as_tensor().device())?)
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
        adam.step(&vars, &[vec![0.5, -3.0]], 0.1).unwrap();
        let w: Vec<f32> = var.as_tensor().to_vec1().unwrap();
        assert!((w[0] - 0.9).abs() < 1e-5 && (w[1] + 1.9).abs() < 1e-5, "{w:?}");
    }

    #[test]
    fn state_round_trips() {
        let var = Var::from_tensor(&Tensor::new(&[1.0f32, 2.0, 3.0], &Device::Cpu).unwrap()).unwrap();
        let vars = vec![("w".to_string(), var)];
        let mut a = Adam::new(&vars, 1e-5).unwrap();
        a.step(&vars, &[vec![0.1, 0.2, 0.3]], 0.01).unwrap();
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
