# A vortex ring's self-induced velocity from Julia (ccall) through the C interface: FMM against the
# direct sum. Run: VFMM_LIB=target/release/libvortex_fmm_c.so julia bindings/c/examples/ring.jl
# Julia arrays are column-major, so a 3×n Matrix{Float64} is exactly the C layout (x, y, z per column).
const lib = get(ENV, "VFMM_LIB", "libvortex_fmm_c")

struct VfmmOptions
    order::Int32
    theta::Float64
    leaf_size::Int32
    tol::Float64
    threads::Int32
    singular_tol::Float64
end

check(status) = status == 0 || error("vortex-fmm: ", unsafe_string(ccall((:vfmm_last_error, lib), Cstring, ())))

n = 20_000
ds = 2π / n
sigma = 4ds
phi = [2π * (p - 0.5) / n for p in 1:n]
x = vcat(cos.(phi)', sin.(phi)', zeros(1, n))
alpha = vcat((-sin.(phi) .* ds)', (cos.(phi) .* ds)', zeros(1, n))
u = zeros(3, n)
u_direct = zeros(3, n)

options = Ref(VfmmOptions(10, 0.5, 64, 0.0, 0, 0.0))
fmm = Ref{Ptr{Cvoid}}(C_NULL)
check(ccall((:vfmm_create, lib), Int32, (Int32, Float64, Ref{VfmmOptions}, Ref{Ptr{Cvoid}}), 1, sigma, options, fmm))
check(ccall((:vfmm_evaluate, lib), Int32,
            (Ptr{Cvoid}, Csize_t, Ptr{Float64}, Ptr{Float64}, Ptr{Float64}, Ptr{Float64}, Csize_t, Ptr{Float64},
             Ptr{Cvoid}, Ptr{Float64}, Ptr{Float64}),
            fmm[], n, x, alpha, C_NULL, C_NULL, n, C_NULL, C_NULL, u, C_NULL))
check(ccall((:vfmm_direct, lib), Int32,
            (Int32, Float64, Int32, Csize_t, Ptr{Float64}, Ptr{Float64}, Ptr{Float64}, Ptr{Float64}, Csize_t,
             Ptr{Float64}, Ptr{Cvoid}, Ptr{Float64}, Ptr{Float64}),
            1, sigma, 0, n, x, alpha, C_NULL, C_NULL, n, C_NULL, C_NULL, u_direct, C_NULL))
err = sqrt(sum(abs2, u - u_direct) / sum(abs2, u_direct))
println("Julia: n = $n, relative L2 error of the FMM vs direct: $err; mean axial speed $(sum(u[3, :]) / n)")
ccall((:vfmm_free, lib), Cvoid, (Ptr{Cvoid},), fmm[])
